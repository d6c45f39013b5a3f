"""Which way the Crazyflie faced at each estimate, as quaternions (x, y, z, w; body to Lighthouse
frame): the EKF's own attitude where the log or the replay has it, else the crossing beam's yaw
from the deck's four sensors.

The crossing beam crosses each sensor's two rays on its own: four points on the deck's
rectangle (``SENSOR_POSITIONS_M``, the body's x-y plane). The rotation about the vertical that
best maps the layout's horizontal offsets onto the points' (least squares, the 2-D case of
Arun's fit) is the yaw. Roll and pitch are taken as zero, as the deck held level: the points
are 3 cm apart and their vertical error (along the rays of stations that look down) is the
crossing beam's largest, so a tilt fitted to them would be mostly noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from . import crossing_beam, crossing_beam_replay
from .constants import SENSOR_POSITIONS_M
from .registry import Estimator
from .series import CROSSING_BEAM, EKF, LOGGED_QUATERNIONS, EstimateSeries
from .system import LighthouseSystem

_LAYOUT = (SENSOR_POSITIONS_M - SENSOR_POSITIONS_M.mean(axis=0)).astype(np.float64)


@dataclass
class Attitude:
    quaternion_xyzw: np.ndarray | None  # (n, 4) per estimate; None: not known (identity)
    source: str  # what it is, or why there is none: one line for a file's header


def yaw_of_points(points: np.ndarray) -> np.ndarray:
    """The yaw (rad) of the deck whose four sensors are at ``points`` ``(n, 4, 3)``, NaN where
    a point is missing."""
    b = points - points.mean(axis=1, keepdims=True)
    a = _LAYOUT
    sin = (a[:, 0] * b[..., 1] - a[:, 1] * b[..., 0]).sum(axis=1)
    cos = (a[:, 0] * b[..., 0] + a[:, 1] * b[..., 1]).sum(axis=1)
    return np.arctan2(sin, cos)


def yaw_quaternions(yaw_rad: np.ndarray) -> np.ndarray:
    """``(n, 4)`` x, y, z, w of rotations by ``yaw_rad`` about the vertical; identity where NaN."""
    half = np.nan_to_num(np.asarray(yaw_rad, np.float64)) / 2
    zero = np.zeros_like(half)
    return np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1)


def crossing_beam_yaw(log: UsdLog, system: LighthouseSystem) -> np.ndarray | None:
    """The yaw (rad) of each logged ``lhCrossingBeam`` estimate, from the corrected angles the
    firmware held when it computed it; None when the log lacks the angles."""
    found = crossing_beam_replay.onboard_state(log, system)
    if found is None:
        return None
    state, pair = found
    points, _, _, _, _ = crossing_beam.crossing_points(state, system, pair, np.float64)
    return yaw_of_points(points)


def _matched(series_t_ms: np.ndarray, event_t_ms: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` of the events at the series' times (a quality gate may have dropped some
    estimates); NaN where an estimate has no event at its time."""
    i = np.clip(np.searchsorted(event_t_ms, series_t_ms), 0, max(len(event_t_ms) - 1, 0))
    out = np.full(len(series_t_ms), np.nan)
    if len(event_t_ms):
        hit = event_t_ms[i] == series_t_ms
        out[hit] = values[i[hit]]
    return out


def attitude(series: EstimateSeries, estimator: Estimator, log: UsdLog,
             system: LighthouseSystem | None) -> Attitude:
    """The attitude of each of ``series``' estimates (made by ``estimator`` from ``log``)."""
    if series.quaternion_xyzw is not None:
        if not estimator.onboard:
            return Attitude(series.quaternion_xyzw, f"the {estimator.name} replay's EKF quaternion")
        fields = log["fixedFrequency"].fields
        names = next(n for n in LOGGED_QUATERNIONS if all(f in fields for f in n))
        return Attitude(series.quaternion_xyzw, f"the Crazyflie's logged {', '.join(names)}")
    if series.kind == EKF:
        return Attitude(None, "identity: the log holds no attitude (neither stateEstimate.q* "
                              "nor kalman.q0-q3 in fixedFrequency)")
    if series.kind == CROSSING_BEAM and estimator.onboard:
        yaw = crossing_beam_yaw(log, system) if system is not None else None
        if yaw is None:
            why = "no system-config.yaml" if system is None else "the log lacks lhAngle events"
            return Attitude(None, f"identity: the crossing beam's yaw needs the sweep angles ({why})")
        yaw = _matched(series.t_ms, log["lhCrossingBeam"].timestamp_ms, yaw)
        missing = int(np.isnan(yaw).sum())
        return Attitude(yaw_quaternions(yaw),
                        "yaw from the crossing beam's four sensor crossing points, roll and "
                        "pitch 0 (the deck taken as level)"
                        + (f"; identity for {missing} estimates without all four" if missing else ""))
    return Attitude(None, f"identity: the {estimator.name} replay gives positions only")
