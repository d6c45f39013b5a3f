"""The tests' fixtures and markers; what they share besides is in ``support.py``.

Markers (registered in pyproject.toml): ``dataset`` tests skip without the real dataset,
``cflib`` tests without a cflib clone, ``slow`` tests without ``$LHLINK_SLOW_TESTS``; so
``pytest -m "not slow and not cflib"`` runs what runs by default, and ``-m dataset`` the
real-data tests alone. A test that asks for the ``dataset`` fixture is marked ``dataset`` too.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from lhlink.mock.server import MockGroup, MockServer
from support import (CFLIB_SKIP_REASON, DATASET, HAS_CFLIB_CLONE, RUN_SLOW, SKIP_REASON,
                     SLOW_SKIP_REASON)

pytest_plugins = ["lhlink.mock.fixtures"]  # virtual_crazyradio, radio_mock

SKIPPED_UNLESS = {"dataset": (DATASET is not None, SKIP_REASON),
                  "cflib": (HAS_CFLIB_CLONE, CFLIB_SKIP_REASON),
                  "slow": (RUN_SLOW, SLOW_SKIP_REASON)}


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        if "dataset" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.dataset)
        for name, (present, reason) in SKIPPED_UNLESS.items():
            if not present and item.get_closest_marker(name):
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture(scope="session")
def dataset() -> Path:
    return DATASET


@pytest.fixture(scope="session")
def swept_folder(tmp_path_factory):
    """``(scene, folder)``: a recording folder without the dataset: 8 s of a simulated hand-held
    sweep with the onboard crossing beam, level and facing the Lighthouse frame's x, its motion
    capture and its stations' system-config.yaml (:func:`support.record`)."""
    from lhlink.mock.motion import Sweep
    from support import dataset_scene, record
    scene = dataset_scene()  # the 2021 build: the crossing beam logged as lhCrossingBeam
    scene.motion = Sweep([0.0, 0.0, 1.0], [0.7, 0.6, 0.4], start_s=0.0)
    folder = tmp_path_factory.mktemp("swept") / "sweep"
    record(folder, scene, 8.0)
    return scene, folder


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
