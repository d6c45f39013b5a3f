"""How much to trust each crossing-beam estimate, from what the Crazyflie itself could compute.

The firmware reports one figure, delta: the mean distance between the two
stations' rays of each sensor. A ray displaced within its station's light
plane (the common failure: a reflection, a sweep of the wrong sensor) moves
the crossing point without opening the rays, so delta misses it. The deck's
geometry does not: the four sensors sit on a known rectangle, so the four
crossing points must too. These features are all onboard-computable:

- ``layout_mm``: RMS over the six sensor pairs of (measured distance - the
  deck's distance) between crossing points;
- ``spread_mm``: RMS distance of the crossing points from their mean, less the
  layout's own;
- ``delta_mm``: the firmware's delta;
- ``ray_angle_deg``: the angle between the two stations' rays (a shallow
  crossing magnifies angle noise along the rays);
- ``range_m``: the mean distance to the two stations;
- ``speed_m_s``: the speed from the previous estimate.

The score is ``layout_mm`` alone: on the shared hand-held LH2 files (the only
recordings here with errors over 5 cm) it separates them best of these
features and of their simple sums (ROC AUC 0.77 and 0.82, delta 0.56 and
0.46), needs no fitted parameter, and so cannot be tuned to the files it is
judged on. ``bench/quality.py`` reports every feature.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from .calibration import lh2_to_lh1
from .constants import LH2, N_SENSORS, SENSOR_POSITIONS_M
from .rays import intersect, ray_directions
from .system import LighthouseSystem

_PAIRS = [(a, b) for a in range(N_SENSORS) for b in range(a + 1, N_SENSORS)]
_LAYOUT = np.array([np.linalg.norm(SENSOR_POSITIONS_M[a] - SENSOR_POSITIONS_M[b]) for a, b in _PAIRS])
_LAYOUT_SPREAD = float(np.sqrt(((SENSOR_POSITIONS_M - SENSOR_POSITIONS_M.mean(0)) ** 2).sum(1).mean()))


@dataclass
class Features:
    layout_mm: np.ndarray
    spread_mm: np.ndarray
    delta_mm: np.ndarray
    ray_angle_deg: np.ndarray
    range_m: np.ndarray
    speed_m_s: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return dict(vars(self))


def features(corrected: np.ndarray, system: LighthouseSystem, pair: tuple[int, int],
             t_ms: np.ndarray) -> Features:
    """Per estimate, from its corrected angles ``(n, sensor, 2 stations, 2 sweeps)``."""
    angles = np.asarray(corrected, np.float64)
    if system.system_type == LH2:
        angles = lh2_to_lh1(angles, np.float64)
    s1, s2 = pair
    ray1 = ray_directions(angles[:, :, 0], system.rotations[s1].astype(np.float64), np.float64)
    ray2 = ray_directions(angles[:, :, 1], system.rotations[s2].astype(np.float64), np.float64)
    o1, o2 = system.origins[s1].astype(np.float64), system.origins[s2].astype(np.float64)
    mid, dist, _ = intersect(o1, ray1, o2, ray2, np.float64)
    pairwise = np.stack([np.linalg.norm(mid[:, a] - mid[:, b], axis=-1) for a, b in _PAIRS], axis=-1)
    layout = np.sqrt(np.mean((pairwise - _LAYOUT) ** 2, axis=-1))
    centre = mid.mean(axis=1)
    spread = np.sqrt((np.linalg.norm(mid - centre[:, None], axis=-1) ** 2).mean(axis=1))
    cos = np.clip(np.sum(ray1 * ray2, axis=-1).mean(axis=1), -1, 1)
    rng = (np.linalg.norm(centre - o1, axis=-1) + np.linalg.norm(centre - o2, axis=-1)) / 2
    step = np.linalg.norm(np.diff(centre, axis=0), axis=-1)
    dt = np.diff(np.asarray(t_ms, np.float64)) / 1000
    speed = np.concatenate([[0.0], np.where(dt > 0, step / np.maximum(dt, 1e-6), 0.0)])
    return Features(layout * 1000, np.abs(spread - _LAYOUT_SPREAD) * 1000, dist.mean(axis=1) * 1000,
                    np.degrees(np.arccos(np.abs(cos))), rng, speed)


def score(f: Features) -> np.ndarray:
    """Higher is worse: how far the four crossing points are from a rigid deck, mm."""
    return f.layout_mm


def onboard_features(log: UsdLog, system: LighthouseSystem) -> Features | None:
    """The features of every logged ``lhCrossingBeam`` estimate, from the corrected angles the
    firmware held when it computed it (None: the log lacks the angles)."""
    from . import crossing_beam_replay
    if "lhAngle" not in log or "lhCrossingBeam" not in log:
        return None
    corrected = crossing_beam_replay.correct_angles(log, system)
    found = crossing_beam_replay.oracle_state(log, corrected, system)
    if found is None:
        return None
    state, pair = found
    return features(state, system, pair, log["lhCrossingBeam"].timestamp_ms)
