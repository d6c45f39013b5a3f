"""lhlink: record Lighthouse experiments with a Crazyflie and measure how good the positioning was.

The same work as the ``lhlink`` command, as a Python API for scripts and
notebooks. From a log to the paper's accuracy figure:

```python
import lhlink

folder = "lh2_crossingBeam_flight"                 # a folder of the public dataset
log = lhlink.decode(f"{folder}/log01")
mocap = lhlink.load_mocap(f"{folder}/mocap01.npy")
config = lhlink.load_system_config(f"{folder}/system-config.yaml")

estimates = lhlink.replay(log, config)             # the onboard crossing beam, in float32
aligned = lhlink.align(estimates, mocap, log)      # clocks, frames and the mocap's latency
print(f"mean error {aligned.accuracy.mean_m * 1000:.1f} mm over {aligned.accuracy.n} points")
```

What is where:

- formats (:mod:`lhlink.protocol`): the uSD log, ``config.txt``, Lighthouse
  memory records, ``system-config.yaml``, motion capture, TUM, CRTP;
- estimators (:mod:`lhlink.estimate`): the onboard crossing beam and EKF,
  replayed offline from raw sweep angles;
- analysis (:mod:`lhlink.analysis`): the paper's alignment and metrics
  (``core``), folders, figures, EKF tuning;
- a real Crazyflie through cflib (:mod:`lhlink.device`), and the simulated one
  that cflib connects to (:mod:`lhlink.mock`).

Importing lhlink changes nothing global: no plotting backend, no logging
configuration.
"""
from __future__ import annotations

__version__ = "0.1.0"


def _bind_protocol_in_a_checkout() -> None:
    """Make the repository's top-level ``protocol/`` folder ``lhlink.protocol`` in a checkout.

    An install maps that folder to ``lhlink.protocol`` (see ``pyproject.toml``). When lhlink is
    imported straight from a source checkout (its root on ``sys.path``, as in a notebook
    started there), no mapping exists, so it is made here, for exactly that one name.
    """
    import importlib.util
    import sys
    from pathlib import Path

    name = f"{__name__}.protocol"
    if name in sys.modules or importlib.util.find_spec(name) is not None:
        return
    source = Path(__file__).resolve().parent.parent / "protocol" / "__init__.py"
    if source.is_file():
        spec = importlib.util.spec_from_file_location(
            name, source, submodule_search_locations=[str(source.parent)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        globals()["protocol"] = module  # what the import system does for a found subpackage
        spec.loader.exec_module(module)


_bind_protocol_in_a_checkout()

import os  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from .analysis.core.alignment import Alignment, AlignmentInput, search_offsets  # noqa: E402
from .analysis.core.alignment import align as _align_at  # noqa: E402
from .analysis.core.alignment import sync_events  # noqa: E402
from .analysis.core.metrics import Accuracy, Precision, accuracy, precision  # noqa: E402
from .analysis.folders import FileResult, FolderResult, analyze_folders, scenario_folders  # noqa: E402
from .device.link import Device  # noqa: E402
from .device.link import connect as _connect  # noqa: E402
from .errors import LhlinkError  # noqa: E402
from .estimate import registry as _registry  # noqa: E402
from .estimate.registry import ESTIMATORS, REPLAYS, Estimator  # noqa: E402
from .estimate.replays import estimates  # noqa: E402
from .estimate.series import EstimateSeries, log_build, onboard  # noqa: E402
from .estimate.system import LighthouseSystem  # noqa: E402
from .mock.scene import DEFAULT_SCENE, Scene  # noqa: E402
from .mock.scene import load as _load_scene  # noqa: E402
from .mock.server import MockServer  # noqa: E402
from .mock.swarm import Swarm  # noqa: E402
from .device.swarm import run_swarm  # noqa: E402
from .protocol import mocap as _mocap  # noqa: E402
from .protocol import system_config as _system_config  # noqa: E402
from .protocol import usdlog as _usdlog  # noqa: E402
from .protocol.errors import FormatError  # noqa: E402
from .protocol.mocap import Mocap  # noqa: E402
from .protocol.system_config import SystemConfig  # noqa: E402
from .protocol.usdlog import UsdLog  # noqa: E402

PathLike = str | os.PathLike

__all__ = [
    "decode", "load_mocap", "load_system_config", "onboard", "log_build", "replay", "align",
    "analyze",
    "precision", "accuracy", "connect", "Device", "run_swarm", "MockServer", "Swarm", "load_scene", "Scene",
    "UsdLog", "Mocap", "SystemConfig", "EstimateSeries", "Alignment", "FolderResult",
    "FileResult", "Accuracy", "Precision", "ESTIMATORS", "REPLAYS", "Estimator", "LhlinkError",
    "FormatError",
    "protocol", "estimate", "analysis", "device", "mock",
]


def decode(source: PathLike | bytes) -> UsdLog:
    """A uSD-card log, from its path or its bytes: one numpy array per event field.

    A log cut short keeps every complete record (``truncated``); a CRC
    mismatch is reported (``crc_ok``), not hidden; damage in the record stream
    costs only the records it hit (``skipped``: the byte ranges stepped
    over). A malformed header raises :class:`FormatError` naming the byte.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        return _usdlog.loads(source)
    return _usdlog.load(source)


def load_mocap(path: PathLike) -> Mocap:
    """A ``mocapNN.npy`` motion-capture track (marker centroid, and the markers if recorded)."""
    return _mocap.load(path)


def load_system_config(path: PathLike) -> SystemConfig:
    """A cfclient ``system-config.yaml``: the stations' geometry and calibration."""
    return _system_config.load(path)


def replay(log: UsdLog, config: SystemConfig | PathLike,
           estimator: str | Estimator = _registry.CROSSING_BEAM_REPLAY.name,
           float64: bool = False) -> EstimateSeries:
    """The onboard estimator replayed from the log's raw sweep angles.

    ``estimator`` is one of :data:`REPLAYS` (or its entry): ``"crossing-beam"``
    (bit-faithful to the firmware's float32 pipeline), ``"ekf"`` (the
    Crazyflie's error-state Kalman filter over the log's IMU samples and
    sweeps), or, for LH2 logs with the deck's raw frames, ``"frames"``,
    ``"frames-relaxed"`` or ``"frames-three-sensor"`` (the crossing beam from
    ``lhUartFrame`` events with the firmware's pulse processor or less
    conservative ones) and ``"frames-compensated"`` (the less conservative
    one's, with the deck's motion between its sweeps taken back). ``float64``
    computes in double precision instead, for comparison. A config whose
    system type contradicts the log is refused; an unknown estimator raises
    :class:`ValueError`.
    """
    chosen = _registry.estimator(estimator, REPLAYS)
    if not isinstance(config, SystemConfig):
        config = _system_config.load(config)
    return estimates(log, chosen, LighthouseSystem.from_config(config),
                     np.float64 if float64 else np.float32)


def align(series: EstimateSeries, mocap: Mocap, log: UsdLog,
          resolution_ms: float = 0.25) -> Alignment:
    """Estimates aligned with motion capture as in the paper's section IV.

    The log's LED on/off events synchronise the clocks (with drift); the
    start and end offsets are searched over ±100 ms to ``resolution_ms``; the
    rigid transform from the Lighthouse to the mocap frame is fitted on the
    valid points. The result's ``accuracy`` holds the eq. (16) statistics.
    """
    pair = AlignmentInput(series, mocap, *sync_events(log))
    offsets, _ = search_offsets(pair, resolution_ms)
    return _align_at(pair, offsets)


def analyze(*folders: PathLike, estimator: str | Estimator = _registry.ONBOARD.name,
            jobs: int = 1) -> list[FolderResult]:
    """Tables II and III and the accuracy of recording folders, as ``lhlink analyze`` prints them.

    A folder without logs stands for its scenario sub-folders (or those of its
    ``data/``, as in the public dataset's repository). ``estimator`` is one of
    :data:`ESTIMATORS` (or its entry). Files that could not be analysed are named in each
    result's ``problems``; motion capture with no log beside it, in its ``left_out``
    (sub-folders passed over: :func:`lhlink.analysis.folders.left_out`). ``jobs``: how many
    files are analysed at once, each in its own process (the same results as one at a time).
    """
    chosen = _registry.estimator(estimator)
    return analyze_folders([f for given in folders for f in scenario_folders(Path(given))],
                           chosen, jobs=jobs)


def connect(uri: str, timeout_s: float = 10.0, op_timeout_s: float = 5.0):
    """A context manager giving a connected :class:`Device` (cflib underneath), for
    ``radio://``, ``usb://``, ``serial://`` or a mock's ``udp://`` URI. Every wait has a
    timeout; a failure raises :class:`LhlinkError` saying what to check."""
    return _connect(uri, timeout_s=timeout_s, op_timeout_s=op_timeout_s)


def load_scene(path: PathLike | None = None) -> Scene:
    """A mock scene (stations, motion, motion-capture room): a scene file, or a packaged
    scene's name (``"four-stations"``, the four-station room); the packaged default one by
    default."""
    return _load_scene(path or DEFAULT_SCENE)
