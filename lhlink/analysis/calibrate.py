"""Base-station geometry refined from motion capture (``lhlink calibrate``).

The paper's precision is far better than its accuracy, and most of the flight
error repeats from file to file: a systematic error of the geometry, not
noise. With a motion-capture track aligned to a recording, the crossing beam
of each estimate can be asked to land on the track. Only the stations'
relative pose shapes the estimates (moving both stations together moves every
estimate rigidly, which the alignment absorbs), so the first station is kept
and the second station's pose is refined, together with the rigid transform
into the motion-capture frame, by robust least squares on every aligned
crossing-beam estimate of every recording given. The motion-capture marker
centroid sits at a fixed offset from the deck's sensors, in the body frame:
the four sensors' crossing points give the deck's attitude, so where the
recordings tilt the deck (by hand) the offset is fitted too; on a deck that
stays level (a flight) it is a translation of the whole track, which the
transform takes, and it is left at zero. The estimates are recomputed from the
corrected sweep angles the Crazyflie held (lhAngle events), so any recording
with crossing-beam estimates and motion capture serves; the rays must meet as
well as land on the track (a pose that only moved the midpoints fits better
and is wrong). Only the pose is refined, not the sweeps' calibration parameters: the
recordings do not support them (``docs/decisions.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from lhlink.protocol import recording, usdlog
from lhlink.protocol.lighthouse_mem import Geometry
from lhlink.protocol.system_config import SystemConfig

from ..errors import AnalysisInputError
from ..estimate import crossing_beam_replay
from ..estimate.constants import SENSOR_POSITIONS_M
from ..estimate.crossing_beam import crossing_points
from ..estimate.system import LighthouseSystem
from .core.alignment import rigid_transform
from .folders import analyze_file

ROBUST_SCALE_M = 0.01  # residuals beyond this count linearly (soft L1): outliers do not steer
TILTED_DEG = 15.0  # a tenth of the estimates tilted this far: the marker offset can be told apart


@dataclass
class Samples:
    """What the fit uses: per aligned estimate, its corrected angles and the true position."""

    corrected: np.ndarray  # (n, sensor, 2 stations, 2 sweeps)
    truth: np.ndarray  # (n, 3) motion capture, its own frame
    rotation: np.ndarray  # the alignment of the first recording, a starting point
    translation: np.ndarray


@dataclass
class Refinement:
    config: SystemConfig
    station: int  # the station whose pose was refined
    moved_mm: float  # how far its origin moved
    turned_deg: float  # how far it turned
    rms_before_mm: float  # aligned residual of the estimates with the recorded config
    rms_after_mm: float
    samples: int
    marker_offset_mm: tuple | None = None  # body frame, deck centre -> markers; None: level deck


def samples_from(paths: list[Path], system: LighthouseSystem) -> Samples:
    """Aligned crossing-beam estimates of every log (with its ``mocapNN.npy``) in ``paths``."""
    corrected, truth, first = [], [], None
    for path in paths:
        log = usdlog.load(path)  # read once, for the alignment and the angles
        al = analyze_file(path, system=system, report_quality=False, log=log).alignment
        if al is None:
            continue
        found = crossing_beam_replay.oracle_state(
            log, crossing_beam_replay.correct_angles(log, system), system)
        if found is None:
            continue
        state, _ = found
        used = al.index[al.valid]
        corrected.append(state[used].astype(np.float64))
        truth.append(al.truth[al.valid])
        first = first or (al.rotation, al.translation)
    if not corrected:
        raise AnalysisInputError("no recording with crossing-beam estimates aligned to motion "
                                 "capture: calibrate needs moving recordings with mocapNN.npy")
    return Samples(np.concatenate(corrected), np.concatenate(truth), *first)


def _with_pose(system: LighthouseSystem, station: int, rotvec, shift) -> LighthouseSystem:
    origins = system.origins.astype(np.float64).copy()
    rotations = system.rotations.astype(np.float64).copy()
    origins[station] = origins[station] + shift
    rotations[station] = Rotation.from_rotvec(rotvec).as_matrix() @ rotations[station]
    return replace(system, origins=origins, rotations=rotations)


def deck_attitudes(mid: np.ndarray) -> np.ndarray:
    """Body -> Lighthouse rotations ``(n, 3, 3)`` that put the deck's sensor layout best onto
    the four crossing points ``(n, sensor, 3)``."""
    rotation, _ = rigid_transform(SENSOR_POSITIONS_M.astype(np.float64), np.moveaxis(mid, 2, 0), np.ones(mid.shape[:2]))
    return rotation


def tilted(samples: Samples, system: LighthouseSystem, pair) -> bool:
    """Whether the recordings tilt the deck enough to tell a marker offset from a translation."""
    mid = crossing_points(samples.corrected, system, pair, np.float64)[0]
    up = deck_attitudes(mid)[:, 2, 2]  # the body z axis's vertical component
    tilt = np.degrees(np.arccos(np.clip(np.abs(up[np.isfinite(up)]), 0, 1)))
    return bool(len(tilt)) and float(np.quantile(tilt, 0.9)) >= TILTED_DEG


def _residuals(params, samples: Samples, system: LighthouseSystem, pair):
    rotvec, shift = params[0:3], params[3:6]
    align_r = Rotation.from_rotvec(params[6:9]).as_matrix()
    moved = _with_pose(system, pair[1], rotvec, shift)
    mid, dist, _, _, _ = crossing_points(samples.corrected, moved, pair, np.float64)
    position = mid.mean(axis=1)
    if len(params) > 12:  # the marker centroid's offset from the deck's centre, body frame
        position = position + deck_attitudes(mid) @ params[12:15]
    aligned = position @ align_r.T + params[9:12]
    # the rays must still meet: a pose that only moves their midpoints onto the track is wrong
    return np.nan_to_num(np.concatenate([(aligned - samples.truth).ravel(), dist.mean(axis=1)]),
                         nan=1.0)


def refine(samples: Samples, config: SystemConfig) -> Refinement:
    """The second station's pose (and the alignment, and the marker offset where the deck
    tilts) that best fits the track, the rays meeting."""
    system = LighthouseSystem.from_config(config)
    pair = tuple(system.stations[:2])
    if len(pair) < 2:
        raise AnalysisInputError("calibrate needs a config with two stations")
    with_offset = tilted(samples, system, pair)
    start = np.concatenate([np.zeros(6), Rotation.from_matrix(samples.rotation).as_rotvec(),
                            samples.translation, np.zeros(3 if with_offset else 0)])
    before = _residuals(start, samples, system, pair)
    fit = least_squares(_residuals, start, args=(samples, system, pair), loss="soft_l1",
                        f_scale=ROBUST_SCALE_M, x_scale="jac")
    rotvec, shift = fit.x[0:3], fit.x[3:6]
    moved = _with_pose(system, pair[1], rotvec, shift)
    geometries = dict(config.geometries)
    geometries[pair[1]] = Geometry(moved.origins[pair[1]], moved.rotations[pair[1]], True)
    n = len(samples.truth)
    rms = lambda r: float(np.sqrt(np.mean((r[:3 * n].reshape(-1, 3) ** 2).sum(axis=1))) * 1000)  # noqa: E731
    offset = tuple(float(v) * 1000 for v in fit.x[12:15]) if with_offset else None
    return Refinement(replace(config, geometries=geometries), pair[1],
                      float(np.linalg.norm(shift) * 1000),
                      float(np.degrees(np.linalg.norm(rotvec))), rms(before), rms(fit.fun),
                      len(samples.truth), offset)


def refine_folders(folders: list[Path], config: SystemConfig) -> Refinement:
    """:func:`refine` on every moving recording of ``folders``."""
    paths = [p for folder in folders for p in recording.logs(Path(folder))]
    return refine(samples_from(paths, LighthouseSystem.from_config(config)), config)
