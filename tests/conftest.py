"""Shared test fixtures: where the real dataset is, and skipping cleanly without it.

The dataset may be laid out as the shared subset (scenario folders and
``config*.txt`` side by side) or as a clone of the public repository
(scenario folders in ``data/``, ``config*.txt`` at the root);
``$LHLINK_DATASET`` may name either the folder of scenario folders or the
repository root.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from lhlink.mock.server import MockGroup, MockServer

pytest_plugins = ["lhlink.mock.fixtures"]  # virtual_crazyradio, radio_mock

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures"


def dataset_root() -> Path | None:
    """The folder holding the scenario folders, from ``$LHLINK_DATASET`` or ``../shared/dataset``."""
    env = os.environ.get("LHLINK_DATASET")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "dataset")
    for path in candidates:
        for folder in (path / "data", path):
            if folder.is_dir() and any(folder.glob("*/log[0-9][0-9]")):
                return folder
    return None


DATASET = dataset_root()
SKIP_REASON = ("real-data test: no dataset at $LHLINK_DATASET or ../shared/dataset "
               "(see README, 'The dataset')")
needs_dataset = pytest.mark.skipif(DATASET is None, reason=SKIP_REASON)


def dataset_file(name: str) -> Path:
    """A file at the dataset's top (``config.txt``): beside the scenario folders or one up."""
    for folder in (DATASET, DATASET.parent) if DATASET else ():
        if (folder / name).is_file():
            return folder / name
    pytest.skip(f"real-data test: no {name} beside the dataset's folders or one level up")


def dataset_logs(pattern: str = "*") -> list[Path]:
    """Every ``logNN`` of the scenario folders matching ``pattern``."""
    return sorted(DATASET.glob(f"{pattern}/log[0-9][0-9]")) if DATASET else []


def present(keys) -> list[str]:
    """The ``folder/file`` keys (of a reference table) whose file the dataset here holds."""
    return sorted(k for k in keys if DATASET and (DATASET / k).is_file())


def smallest_log() -> Path | None:
    logs = dataset_logs()
    return min(logs, key=lambda p: p.stat().st_size) if logs else None


def log_id(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


@pytest.fixture(scope="session")
def dataset() -> Path:
    if DATASET is None:
        pytest.skip(SKIP_REASON)
    return DATASET


@pytest.fixture(scope="session")
def swept_folder(tmp_path_factory):
    """``(scene, folder)``: a recording folder without the dataset: 8 s of a simulated hand-held
    sweep with the onboard crossing beam, level and facing the Lighthouse frame's x, its motion
    capture and its stations' system-config.yaml (:mod:`simulated`)."""
    from lhlink.mock.motion import Sweep
    from lhlink.mock.scene import DEFAULT_SCENE, load
    from simulated import record
    scene = load(DEFAULT_SCENE)
    scene.motion = Sweep([0.0, 0.0, 1.0], [0.7, 0.6, 0.4], start_s=0.0)
    folder = tmp_path_factory.mktemp("swept") / "sweep"
    record(folder, scene, 8.0)
    return scene, folder


def folder_of_files(tmp_path: Path, keys: list[str]) -> Path:
    """A folder holding only the given ``folder/logNN`` files (as links), with their mocap files
    and the folder's system-config.yaml: so a folder figure covers exactly the files named."""
    source = DATASET / keys[0].split("/")[0]
    target = tmp_path / source.name
    target.mkdir(parents=True, exist_ok=True)
    for key in keys:
        log = DATASET / key
        for path in (log, log.with_name(f"mocap{log.name[3:]}.npy")):
            if path.exists() and not (target / path.name).exists():
                (target / path.name).symlink_to(path)
    if (source / "system-config.yaml").exists():
        (target / "system-config.yaml").symlink_to(source / "system-config.yaml")
    return target


@pytest.fixture(autouse=True)
def stop_what_the_test_started(monkeypatch):
    """Every mock and child process a test starts is stopped when it ends, passed or failed: a
    mock left serving in the interpreter (its threads, its short thread switch) would slow and
    confuse every test after it, and a child left running would outlive the run."""
    started: list = []

    def recording(cls, method):
        original = getattr(cls, method)

        def wrapper(self, *args, **kwargs):
            started.append(self)
            return original(self, *args, **kwargs)
        monkeypatch.setattr(cls, method, wrapper)

    recording(MockServer, "start")
    recording(MockGroup, "__enter__")
    recording(subprocess.Popen, "__init__")
    yield
    for thing in reversed(started):
        if isinstance(thing, subprocess.Popen):
            if thing.poll() is None:
                thing.kill()
                thing.wait(timeout=30)
        elif isinstance(thing, MockGroup):
            if not thing._stop.is_set():
                thing.__exit__(None, None, None)
        elif not thing._stop.is_set():
            thing.stop()


def without_field(data: bytes, event: str, name: str) -> bytes:
    """A log's bytes re-encoded with one field of one event left out of its header and records
    (a log from a firmware that did not log it)."""
    from dataclasses import replace
    from lhlink.protocol import usdlog
    log = usdlog.loads(data)
    types = tuple(replace(et, fields=tuple(f for f in et.fields if f.name != name))
                  if et.name == event else et for et in log.event_types)
    events = {et.name: replace(log.events[et.name], type=et,
                               fields={k: v for k, v in log.events[et.name].fields.items()
                                       if (et.name, k) != (event, name)}) for et in types}
    return usdlog.dumps(replace(log, event_types=types, events=events))
