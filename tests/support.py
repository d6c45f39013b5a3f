"""What the tests share besides their fixtures (those are in ``conftest.py``): where the real
dataset and a cflib clone are, the known-truth recordings, logs and systems they build, the mock
they start, the CLI runner and the simulated clock's stepper.

The dataset may be laid out as the shared subset (scenario folders and ``config*.txt`` side by
side) or as a clone of the public repository (scenario folders in ``data/``, ``config*.txt`` at
the root); ``$LHLINK_DATASET`` may name either the folder of scenario folders or the repository
root. Tests that need it are marked ``dataset`` and skip without it; ``cflib`` marks those that
run a clone of ``bitcraze/crazyflie-lib-python`` (``$CFLIB_REPO``), ``slow`` those that run only
with ``$LHLINK_SLOW_TESTS`` (docs/testing.md).
"""
from __future__ import annotations

import os
import shutil
import sys
import threading
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from lhlink.cli.main import main
from lhlink.estimate import calibration
from lhlink.estimate.constants import LH1
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, SCENES, Scene, load, looking_at
from lhlink.mock.server import CARD_CONFIGS, LinkSettings, MockServer
from lhlink.protocol.firmware import DATASET_BUILD
from lhlink.protocol import system_config, usdlog
from lhlink.protocol.lighthouse_mem import Calibration, SweepCalibration
from lhlink.protocol.usdlog import FIXED_FREQUENCY_ID, EventType, Field, LogWriter

cflib.crtp.init_drivers()

# --- where things are -------------------------------------------------------------------------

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


def smallest_log(pattern: str = "*") -> Path | None:
    logs = dataset_logs(pattern)
    return min(logs, key=lambda p: p.stat().st_size) if logs else None


def log_id(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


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


CFLIB_REPO = Path(os.environ["CFLIB_REPO"]) if os.environ.get("CFLIB_REPO") else None
HAS_CFLIB_CLONE = CFLIB_REPO is not None and (CFLIB_REPO / "examples").is_dir()
CFLIB_SKIP_REASON = ("needs a clone of bitcraze/crazyflie-lib-python in $CFLIB_REPO "
                     "(see docs/testing.md)")
RUN_SLOW = bool(os.environ.get("LHLINK_SLOW_TESTS"))
SLOW_SKIP_REASON = "minutes more: set $LHLINK_SLOW_TESTS to run it"

# --- known truth ------------------------------------------------------------------------------

SCENE_CONFIG = SCENES / "default-system-config.yaml"
"""The packaged scene's stations, as a ``system-config.yaml``."""


def big_log(size: int) -> bytes:
    """A synthetic log of about ``size`` bytes, as the mock's last closed file."""
    et = EventType(FIXED_FREQUENCY_ID, "fixedFrequency", (Field("stateEstimate.x", "f"),))
    writer = LogWriter(2, (et,))
    for k in range(size // et.record_size(2)):
        writer.add("fixedFrequency", 1000 * k, [k * 1e-3])
    return writer.finish()


def make_system(system_type: int, calibrated: bool = True, seed: int = 3) -> LighthouseSystem:
    """Two stations looking down at the origin from 2-3 m, with LH-like calibrations."""
    return LighthouseSystem.from_config(make_config(system_type, calibrated, seed))


def make_config(system_type: int, calibrated: bool = True,
                seed: int = 3) -> system_config.SystemConfig:
    """:func:`make_system`'s stations as a ``system-config.yaml`` holds them."""
    rng = np.random.default_rng(seed)
    geos, cals = {}, {}
    for sid, (x, y) in enumerate([(-2.0, -0.5), (0.5, -2.5)]):
        geos[sid] = looking_at([x, y, 2.8], [0.0, 0.0, 0.0])  # rotor x axis at the origin
        sweeps = tuple(SweepCalibration(*(rng.normal(0, 0.01, 7) if calibrated else np.zeros(7)))
                       for _ in range(2))
        cals[sid] = Calibration(sweeps, sid, True)
    return system_config.SystemConfig(system_type, geos, cals)


def ring_config(n: int, radius_m: float = 4.0, seed: int = 5) -> system_config.SystemConfig:
    """``n`` LH2 stations (ids 0 to n-1) evenly on a circle ``radius_m`` round the origin, 2.8 m
    up, aimed at a point 0.5 m above it, with LH-like calibrations: a room of any size."""
    rng = np.random.default_rng(seed)
    geos, cals = {}, {}
    for sid in range(n):
        a = 2 * np.pi * sid / n
        geos[sid] = looking_at([radius_m * np.cos(a), radius_m * np.sin(a), 2.8], [0.0, 0.0, 0.5])
        sweeps = tuple(SweepCalibration(*map(float, rng.normal(0, 0.01, 7).astype(np.float32)))
                       for _ in range(2))  # float32 values, as a file saved from a Crazyflie
        cals[sid] = Calibration(sweeps, 1000 + sid, True)
    return system_config.SystemConfig(2, geos, cals)


ANGLE_FIELDS = tuple(usdlog.Field(n, t) for n, t in (("sensor", "B"), ("basestation", "B"),
                                                       ("sweep", "B"), ("angle", "f"),
                                                       ("correctedAngle", "f")))


def kinds_of_angles_log(system: LighthouseSystem) -> bytes:
    """One sensor's angles from one LH1 station, each kind of event the replay tells apart:
    a lone sweep before any pair (its slot's value unknown), a pair, a lone sweep logging that
    pair's correction, a pair whose logged correction is of the lone sweep's angle (a newer
    sweep 0 written beside it), and a pair logged with values no rule gives."""
    writer = usdlog.LogWriter(2, (usdlog.EventType(1, "lhAngle", ANGLE_FIELDS),))
    calib = system.calibrations[[0]]

    def corrected(a0, a1):
        return correct_pair(a0, a1, calib)
    a = corrected(0.10, 0.20)
    older = corrected(0.12, 0.25)
    events = [(0, 0.11, 0.0), (0, 0.10, a[0]), (1, 0.20, a[1]), (0, 0.12, a[0]),
              (0, 0.13, older[0]), (1, 0.25, older[1]), (0, 0.14, 0.5), (1, 0.26, 0.6)]
    for k, (sweep, angle, logged) in enumerate(events):
        writer.add("lhAngle", 1_000_000 + 33_000 * k, [0, 0, sweep, angle, float(logged)])
    return writer.finish()


def correct_pair(a0: float, a1: float, calib: np.ndarray) -> np.ndarray:
    return calibration.correct(np.array([[a0, a1]], np.float32), calib, LH1)[0]


def build_scene(build: str, path: Path = DEFAULT_SCENE) -> Scene:
    """A scene (the packaged one by default, loaded afresh) on firmware build ``build``."""
    return replace(load(path), firmware=build)


def dataset_scene(path: Path = DEFAULT_SCENE) -> Scene:
    """A scene (the packaged one by default, loaded afresh) on the dataset's firmware build,
    2021: its card links lhAngle, lhUartFrame and lhCrossingBeam, which the tests of that
    build's Lighthouse pipeline read (the mock's default build, 2026.08, has none of them)."""
    return build_scene(DATASET_BUILD, path)


LED_MARGIN_S = 0.5
"""The log runs this long before the LEDs go on and after they go off, as in the dataset."""


def record(folder: Path, scene: Scene, seconds: float, method: int = 0,
           config: str | None = None,
           onboard: system_config.SystemConfig | None = None) -> SimCrazyflie:
    """``folder`` as the room leaves it: ``log00`` with the LEDs lit for ``seconds``, the motion
    capture's ``mocap00.npy`` and the scene's stations as ``system-config.yaml``. ``method`` is
    ``lighthouse.method`` (0 crossing beam, 1 EKF); ``config`` the card's ``config.txt`` text
    (default: a fresh mock card's for the scene's build); ``onboard`` the stations the Crazyflie
    knows, if not the scene's true ones (an estimated geometry uploaded)."""
    folder.mkdir(parents=True)
    if config is None:
        shutil.copy(CARD_CONFIGS[scene.firmware], folder / "config.txt")
    else:
        (folder / "config.txt").write_text(config)
    system_config.dump(scene.system, folder / "system-config.yaml")
    cf = SimCrazyflie(scene, folder)
    if onboard is not None:
        cf.lighthouse_memory.load(onboard.geometries, onboard.calibrations)
    cf.set_param("lighthouse.method", method)
    cf.set_param("activeMarker.mode", 0)
    cf.usd.set_logging(1, cf.cf_us(0))
    cf.advance(cf.t + LED_MARGIN_S)
    cf.set_param("activeMarker.mode", 1)
    cf.advance(cf.t + seconds)
    cf.set_param("activeMarker.mode", 0)
    cf.advance(cf.t + LED_MARGIN_S)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    (folder / "config.txt").unlink()  # the card's, not the recording's
    return cf


def last_log(cf: SimCrazyflie) -> usdlog.UsdLog:
    return usdlog.loads(cf.usd.last_closed)


# --- the mock, the CLI, the clock -------------------------------------------------------------

class ManualClock:
    """A wall clock the test moves itself (``MockServer(clock=...)``): nothing waits on real time."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def mock_server(tmp_path: Path, name: str = "card", **kwargs) -> MockServer:
    """The one way the tests make a mock: on a free UDP port, its card a folder of ``tmp_path``
    (use it with ``with``; the ``stop_what_the_test_started`` fixture stops it if a test does
    not)."""
    return MockServer(port=0, card=tmp_path / name, **kwargs)


@contextmanager
def connected(tmp_path, speed: float = 1.0, link: LinkSettings | None = None, **kwargs):
    with mock_server(tmp_path, speed=speed, link=link, **kwargs) as mock:
        cf = Crazyflie(rw_cache=str(tmp_path / "cache"))
        with SyncCrazyflie(mock.uri, cf=cf) as scf:
            yield mock, scf


def read_memory(cf, mem, timeout: float = 30.0) -> bytes | None:
    """Read a whole memory through cflib's generic memory interface."""
    done = threading.Event()
    result = {}

    def ok(m, addr, data):
        if m.id == mem.id:
            result["data"] = bytes(data)
            done.set()

    def failed(m, addr, data):
        if m.id == mem.id:
            done.set()

    cf.mem.mem_read_cb.add_callback(ok)
    cf.mem.mem_read_failed_cb.add_callback(failed)
    cf.mem.read(mem, 0, mem.size)
    done.wait(timeout)
    cf.mem.mem_read_cb.remove_callback(ok)
    cf.mem.mem_read_failed_cb.remove_callback(failed)
    return result.get("data")


def refresh_memories(cf, timeout: float = 10.0):
    done = threading.Event()
    cf.mem.refresh(done.set)
    assert done.wait(timeout), "memory refresh did not finish"


def set_param(cf, name: str, value, timeout: float = 10.0) -> str:
    """Set a parameter and wait until the Crazyflie's answer updates cflib's cached value."""
    group, short = name.split(".")
    done = threading.Event()
    seen = {}

    def updated(full_name, new_value):
        seen["value"] = new_value
        done.set()

    cf.param.add_update_callback(group=group, name=short, cb=updated)
    cf.param.set_value(name, value)
    assert done.wait(timeout), f"no answer to setting {name}"
    cf.param.remove_update_callback(group=group, name=short, cb=updated)
    return seen["value"]


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    if err:  # to the process's stderr as well: a failing test's report then shows every command's
        print(f"lhlink {' '.join(map(str, argv))}: {err}", file=sys.__stderr__)
    return code, out, err


def step(cf: SimCrazyflie, seconds: float, every: float = 0.05, each=None):
    """Advance ``cf`` ``seconds`` of simulated time, ``every`` at a time, calling ``each()``
    before each slice (a client's setpoints, say)."""
    end = cf.t + seconds
    while cf.t < end - 1e-9:
        if each:
            each()
        cf.advance(min(end, cf.t + every))
