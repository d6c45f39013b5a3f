"""What a firmware 2026.08 log holds of its Lighthouse path, read back for the offline replays.

2026.08 logs no ``lhAngle``: its Lighthouse data reaches the card through the estimator's
triggers (estimator.c's ``estimatorEnqueue``), with log variables read when they fire:

- method 1 (the EKF): ``estSweepAngle`` per enqueued sweep, its ``sweepAngle`` the pulse
  processor's raw angle (lighthouse_position_est.c's ``estimatePositionSweepsLh2`` enqueues
  ``baseStationMeasurementsLh2[bs].sensorMeasurements[s].angles``: neither calibrated nor
  converted to V1; the calibration is in the filter's measurement model), ``t`` the plane's
  tilt (0 for LH1); ``estYawError`` per station frame, the yaw error the filter took.
  :func:`measurements` gives them in the order the filter took them, for
  :func:`lhlink.estimate.ekf_replay.replay_ekf`;
- method 0 (the crossing beam): ``estPosition`` per enqueued position; with the
  ``lighthouse.angle*`` variables (:data:`CROSSING_BEAM_ANGLES`: the four sensors' corrected
  V1 angles of stations 0 and 1, still in place when the position is enqueued) the estimate is
  computed again from them (:func:`crossing_beam`), exactly where stations 0 and 1 made it.

Which pair made a crossing-beam estimate is in no log variable. ``usePulseResultCrossingBeams``
pairs the station whose second sweep just completed with the next one up, wrapping, whose
sensor 0 holds two valid angles (``findOtherBaseStation``), and that validity (``validCount``) is
not logged: the angles stay in the struct after they are used or go stale (only ``validCount``
is cleared), and a station result the LH2 throttle discards refreshes a station's angles without
an event. So in a room of more than two stations the log cannot tell the estimates of stations
0 and 1 from the others. :func:`crossing_beam` computes every estimate again from the logged
angles of stations 0 and 1, and :func:`crossing_beam_check` compares them with the logged
positions bit for bit: a check, not a selection. With stations 0 and 1 alone every estimate is
theirs and each must come out the same; with more, an estimate that does not came from a pair
with another station, whose angles the log does not hold.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from .calibration import correct, lh2_to_lh1
from .constants import LH1, LH2, N_SENSORS, N_SWEEPS
from .lighthouse_core_v2 import crossing_beam_mean, crossing_beam_v1
from .series import CROSSING_BEAM, EstimateSeries
from .system import LighthouseSystem

SWEEPS, YAW, POSITION = "estSweepAngle", "estYawError", "estPosition"
CROSSING_BEAM_ANGLES = tuple(
    f"lighthouse.angle{bs}{axis}{f'_{sensor}' if sensor else ''}"
    for bs in (0, 1) for sensor in range(N_SENSORS) for axis in "xy")
"""The log variables an ``estPosition`` event needs for the crossing beam to be replayed:
station 0's then station 1's, per sensor the two V1 angles (lighthouse_core.c's LOG_GROUP)."""
CROSSING_BEAM_PAIR = (0, 1)  # the only stations whose angles the log group holds


def is_v2_log(log: UsdLog) -> bool:
    """Whether the log holds 2026.08's Lighthouse triggers rather than 2021's ``lhAngle``."""
    return "lhAngle" not in log and (SWEEPS in log or POSITION in log)


def _file_order(log: UsdLog, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The records of events ``names`` merged in file order: per record which of ``names``,
    and its index among that event's records."""
    types = [et.name for et in log.event_types]
    which, index, position = [], [], []
    for k, name in enumerate(names):
        if name not in log:
            continue
        at = np.flatnonzero(log.record_event == types.index(name))
        which.append(np.full(len(at), k))
        index.append(np.arange(len(at)))
        position.append(at)
    if not position:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.argsort(np.concatenate(position), kind="stable")
    return np.concatenate(which)[order], np.concatenate(index)[order]


def logged_system_type(log: UsdLog) -> int | None:
    """The Lighthouse system the sweeps came from: LH2's planes are tilted (``t`` = -/+ pi/6),
    LH1's are not; None without sweeps."""
    if SWEEPS not in log:
        return None
    return LH2 if np.any(log[SWEEPS]["t"] != 0) else LH1


@dataclass
class Measurements:
    """The filter's Lighthouse measurements in the order it took them: sweeps (``yaw`` NaN) and,
    where logged, yaw errors (``station`` -1, ``yaw`` its value). ``frame_end`` marks a
    station frame's last sweep and ``v1`` holds that station's corrected V1 angles ``(sensor,
    2)`` then, for a replay that works the yaw error out itself (``yaw_logged`` False)."""

    t_raw: np.ndarray
    t_ms: np.ndarray
    sensor: np.ndarray
    station: np.ndarray
    sweep: np.ndarray
    angle: np.ndarray
    yaw: np.ndarray
    yaw_logged: bool
    frame_end: np.ndarray
    v1: np.ndarray  # (n, sensor, 2), NaN but at frame ends


def measurements(log: UsdLog, system: LighthouseSystem) -> Measurements:
    """The sweeps and yaw errors of a 2026.08 log (see the module's docstring)."""
    if SWEEPS not in log:
        raise EstimatorInputError("the log has no estSweepAngle events (the sweeps 2026.08 "
                                  "enqueues for its EKF): record with them in config.txt")
    found = logged_system_type(log)
    if found != system.system_type:
        raise EstimatorInputError(f"the config is for LH{system.system_type} but the log's "
                                  f"sweeps are LH{found}'s (estSweepAngle's plane tilt t)")
    which, index = _file_order(log, (SWEEPS, YAW))
    s, y = log[SWEEPS], log[YAW] if YAW in log else None
    n = len(which)
    is_sweep = which == 0
    si, yi = index[is_sweep], index[~is_sweep]

    def column(sweep_values, yaw_values, dtype):
        out = np.empty(n, dtype)
        out[is_sweep] = sweep_values[si]
        out[~is_sweep] = yaw_values
        return out

    t_raw = column(s.timestamp_raw, y.timestamp_raw[yi] if y is not None else [], np.int64)
    t_ms = column(s.timestamp_ms, y.timestamp_ms[yi] if y is not None else [], np.float64)
    sensor = column(s["sensorId"].astype(np.int64), -1, np.int64)
    station = column(s["baseStationId"].astype(np.int64), -1, np.int64)
    sweep = column(s["sweepId"].astype(np.int64), -1, np.int64)
    angle = column(np.asarray(s["sweepAngle"], np.float64), np.nan, np.float64)
    yaw = column(np.full(len(s), np.nan), y["yawError"][yi].astype(np.float64)
                 if y is not None else [], np.float64)
    frame_end, v1 = _frames(sensor, station, sweep, angle, system)
    return Measurements(t_raw, t_ms, sensor, station, sweep, angle, yaw, y is not None,
                        frame_end, v1)


def _frames(sensor, station, sweep, angle, system: LighthouseSystem):
    """Where each station frame's sweeps end (the firmware enqueues a station's sweeps sensor by
    sensor, sweep 0 then 1, then its yaw error), and the station's corrected V1 angles then: the
    frame's sensors with both sweeps corrected and converted, the others what they last were
    (the firmware's result struct keeps them)."""
    n = len(sensor)
    slot = sensor * N_SWEEPS + sweep
    is_sweep = station >= 0
    frame_end = np.zeros(n, bool)
    v1 = np.full((n, N_SENSORS, 2), np.nan, np.float32)
    memory: dict[int, np.ndarray] = {}
    start = None
    for i in range(n + 1):
        new = i == n or not is_sweep[i] or start is None or station[i] != station[start] \
            or slot[i] <= slot[i - 1]
        if new and start is not None:
            end = i - 1
            frame_end[end] = True
            bs = int(station[start])
            raw = np.full((N_SENSORS, N_SWEEPS), np.nan, np.float32)
            raw[sensor[start:i], sweep[start:i]] = angle[start:i]
            held = memory.setdefault(bs, np.zeros((N_SENSORS, 2), np.float32))
            both = ~np.isnan(raw).any(axis=1)
            if both.any():
                calib = np.broadcast_to(system.calibrations[bs], (int(both.sum()), 2, 7))
                corrected = correct(raw[both], calib, system.system_type)
                held[both] = lh2_to_lh1(corrected) if system.system_type == LH2 else corrected
            v1[end] = held
            start = None
        if i < n and is_sweep[i] and start is None:
            start = i
    return frame_end, v1


def crossing_beam(log: UsdLog, system: LighthouseSystem) -> EstimateSeries:
    """The crossing beam's estimates, computed again from the V1 angles of stations 0 and 1 each
    ``estPosition`` event logged, as the firmware computes a pair's (estimatePositionCrossingBeams;
    the result does not depend on which of the two completed: the rays' closest points are
    computed symmetrically). One per event; NaN where a station's angles are not yet logged (the
    struct starts zeroed) or their rays give no position. In a room of more stations the ones
    another pair made come out otherwise (see the module's docstring and
    :func:`crossing_beam_check`)."""
    if POSITION not in log:
        raise EstimatorInputError("the log has no estPosition events (the positions 2026.08's "
                                  "crossing beam enqueues): record with them in config.txt")
    e = log[POSITION]
    missing = [name for name in CROSSING_BEAM_ANGLES if name not in e.fields]
    if missing:
        raise EstimatorInputError(f"estPosition lacks {len(missing)} of the crossing beam's "
                                  f"angles ({', '.join(missing[:2])}...): log "
                                  f"lighthouse.angle0x ... angle1y_3 with it to replay it")
    absent = [bs for bs in CROSSING_BEAM_PAIR if not system.valid[bs]]
    if absent:
        raise EstimatorInputError(f"the log's lighthouse.angle* are stations 0 and 1's; the "
                                  f"config has no station {absent[0]} to compute them with")
    angles = np.stack([e[name] for name in CROSSING_BEAM_ANGLES], -1).astype(np.float32)
    angles = angles.reshape(len(e), 2, N_SENSORS, 2)
    position = np.full((len(e), 3), np.nan)
    delta = np.full(len(e), np.nan)
    for k in np.flatnonzero((angles != 0).any(axis=3).all(axis=(1, 2))):
        # one at a time, as the firmware (and the mock) computes them
        found = crossing_beam_mean(*crossing_beam_v1(angles[k], system, *CROSSING_BEAM_PAIR))
        if found is not None:
            position[k], delta[k] = found
    return EstimateSeries(CROSSING_BEAM, e.timestamp_ms, position, delta, e.timestamp_ms)


@dataclass(frozen=True)
class CrossingBeamCheck:
    """How the crossing beam computed again (:func:`crossing_beam`) compares with the positions
    logged beside its angles: ``identical`` bit for bit (float32, as logged), ``differ`` not,
    ``uncomputed`` with no position from stations 0 and 1's angles; ``other_stations`` the
    configured stations a pair may have had instead of 0 and 1 (none: every estimate is theirs,
    and one that differs is a fault)."""

    logged: int
    identical: int
    differ: int
    uncomputed: int
    other_stations: tuple[int, ...]
    max_err_m: float | None  # the largest difference of those computed, None without one

    @property
    def cannot_recompute(self) -> int:
        """The estimates the log's angles cannot give again: another pair's, where there may be one."""
        return self.differ + self.uncomputed if self.other_stations else 0


def crossing_beam_check(log: UsdLog, system: LighthouseSystem,
                        replayed: EstimateSeries) -> CrossingBeamCheck:
    """``replayed`` (:func:`crossing_beam` of ``log``) against the positions logged with it."""
    e = log[POSITION]
    logged = np.stack([e[f"lighthouse.{a}"] for a in "xyz"], -1).astype(np.float32)
    computed = np.isfinite(replayed.position).all(axis=1)
    diff = np.linalg.norm(replayed.position[computed].astype(np.float32) - logged[computed], axis=1)
    identical = int((diff == 0).sum())
    others = tuple(int(s) for s in system.stations if s not in CROSSING_BEAM_PAIR)
    return CrossingBeamCheck(len(e), identical, int(computed.sum()) - identical,
                             int((~computed).sum()), others,
                             float(diff.max()) if len(diff) else None)
