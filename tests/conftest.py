"""Shared test fixtures: where the real dataset is, and skipping cleanly without it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures"


def dataset_root() -> Path | None:
    """``$LHLINK_DATASET`` if set, else ``../shared/dataset`` beside the project root."""
    env = os.environ.get("LHLINK_DATASET")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "dataset")
    for path in candidates:
        if path.is_dir() and any(path.glob("*/log*")):
            return path
    return None


DATASET = dataset_root()
SKIP_REASON = ("real-data test: no dataset at $LHLINK_DATASET or ../shared/dataset "
               "(see README, 'The dataset')")
needs_dataset = pytest.mark.skipif(DATASET is None, reason=SKIP_REASON)


def dataset_logs() -> list[Path]:
    return sorted(DATASET.glob("*/log[0-9][0-9]")) if DATASET else []


def log_id(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


@pytest.fixture(scope="session")
def dataset() -> Path:
    if DATASET is None:
        pytest.skip(SKIP_REASON)
    return DATASET
