"""Helpers for the bench scripts: find the dataset, time a call robustly."""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def dataset_root() -> Path:
    """The folder of scenario folders: ``$LHLINK_DATASET`` (a clone's root or its ``data/``)
    or ``../shared/dataset``, as the tests find it."""
    from conftest import dataset_root as find
    path = find()
    if path is None:
        sys.exit("no dataset at $LHLINK_DATASET or ../shared/dataset: set LHLINK_DATASET")
    return path


def best_time(fn, repeat: int = 7) -> float:
    """Fastest of ``repeat`` runs: the least disturbed by other load on the machine."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def largest_log(pattern: str):
    """The largest shared log matching ``pattern``, decoded, with its folder's Lighthouse system."""
    from lhlink.estimate.system import LighthouseSystem
    from lhlink.protocol import system_config, usdlog
    path = max(dataset_root().glob(pattern), key=lambda p: p.stat().st_size)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    return path, usdlog.load(path), system
