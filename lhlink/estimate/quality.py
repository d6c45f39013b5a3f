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
- ``speed_m_s``: the speed from the previous estimate;
- ``sweep_gap_ms``: how long the four sweeps took, first to last (NaN where
  their times are not known);
- ``motion_mm``: how far the deck's motion between the four sweeps moved the
  estimate (:mod:`.motion`), from each sweep's time: the deck's frames have
  them, as the firmware does; NaN where the log lacks ``lhUartFrame``.

The score is ``layout_mm + motion_mm`` (``motion_mm`` counted 0 where not
known), both millimetres of position error, with no fitted parameter: large errors of a
moving deck are mostly its motion between the sweeps, which delta cannot see (why this score:
``docs/decisions.md``; how well it predicts: ``bench/research.py``, ``docs/results.md``). The
velocity needs the next estimate: onboard the score is one estimate late.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from . import crossing_beam, crossing_beam_replay, frames
from .constants import LH2, N_SENSORS, SENSOR_POSITIONS_M
from .motion import motion_shift
from .registry import LH2_FIRMWARE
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
    sweep_gap_ms: np.ndarray
    motion_mm: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return dict(vars(self))


def features(corrected: np.ndarray, system: LighthouseSystem, pair: tuple[int, int],
             t_ms: np.ndarray, sweep_s: np.ndarray | None = None) -> Features:
    """Per estimate, from its corrected angles ``(n, sensor, 2 stations, 2 sweeps)`` and, if
    known, each sweep's time ``(n, 2 stations, 2 sweeps)`` in s from the estimate's."""
    mid, dist, _, ray1, ray2 = crossing_beam.crossing_points(corrected, system, pair, np.float64)
    o1, o2 = (system.origins[s].astype(np.float64) for s in pair)
    pairwise = np.stack([np.linalg.norm(mid[:, a] - mid[:, b], axis=-1) for a, b in _PAIRS], axis=-1)
    layout = np.sqrt(np.mean((pairwise - _LAYOUT) ** 2, axis=-1))
    centre = mid.mean(axis=1)
    spread = np.sqrt((np.linalg.norm(mid - centre[:, None], axis=-1) ** 2).mean(axis=1))
    cos = np.clip(np.sum(ray1 * ray2, axis=-1).mean(axis=1), -1, 1)
    rng = (np.linalg.norm(centre - o1, axis=-1) + np.linalg.norm(centre - o2, axis=-1)) / 2
    step = np.linalg.norm(np.diff(centre, axis=0), axis=-1)
    dt = np.diff(np.asarray(t_ms, np.float64)) / 1000
    speed = np.concatenate([[0.0], np.where(dt > 0, step / np.maximum(dt, 1e-6), 0.0)])
    if sweep_s is None:
        gap = motion = np.full(len(centre), np.nan)
    else:
        times = np.asarray(sweep_s, np.float64).reshape(len(centre), -1)
        gap = times.max(axis=1) - times.min(axis=1)
        motion = np.linalg.norm(
            motion_shift(centre, np.asarray(t_ms, np.float64) / 1000, sweep_s, system, pair), axis=1)
    return Features(layout * 1000, np.abs(spread - _LAYOUT_SPREAD) * 1000, dist.mean(axis=1) * 1000,
                    np.degrees(np.arccos(np.abs(cos))), rng, speed, gap * 1000, motion * 1000)


def score(f: Features) -> np.ndarray:
    """Higher is worse, mm: how far the four crossing points are from a rigid deck, plus how far
    the deck's motion between the sweeps moved the estimate (where the sweeps' times are known)."""
    return f.layout_mm + np.nan_to_num(f.motion_mm)


def onboard_features(log: UsdLog, system: LighthouseSystem) -> Features | None:
    """The features of every logged ``lhCrossingBeam`` estimate, from the corrected angles the
    firmware held when it computed it (None: the log lacks the angles)."""
    found = crossing_beam_replay.onboard_state(log, system)
    if found is None:
        return None
    state, pair = found
    t_ms = log["lhCrossingBeam"].timestamp_ms
    return features(state, system, pair, t_ms, onboard_sweep_times(log, system, t_ms))


MATCH_MS = 2.0  # an onboard estimate and the frame replay's trigger this close are the same one


def onboard_sweep_times(log: UsdLog, system: LighthouseSystem, t_ms: np.ndarray) -> np.ndarray | None:
    """Each logged estimate's sweep times ``(n, 2 stations, 2 sweeps)``, s from the estimate:
    the log's frames through the firmware's own pulse processor (:mod:`.frames`) trigger the
    same estimates, each matched to the logged one nearest in time (NaN where none within
    MATCH_MS: the card's queue dropped frames). None without frames or for LH1."""
    if system.system_type != LH2 or "lhUartFrame" not in log or not len(t_ms):
        return None
    p = frames.fed_log(log, system, LH2_FIRMWARE)
    if not p.out:
        return None
    replay_ms = np.array([o.t_us for o in p.out], np.float64) / 1000
    sweep_s = frames.sweep_times(p.out)
    t = np.asarray(t_ms, np.float64)
    right = np.searchsorted(replay_ms, t).clip(0, len(replay_ms) - 1)
    left = (right - 1).clip(0)
    j = np.where(np.abs(replay_ms[left] - t) < np.abs(replay_ms[right] - t), left, right)
    out = sweep_s[j]
    out[np.abs(replay_ms[j] - t) > MATCH_MS] = np.nan
    return out
