"""Firmware 2026.08's Lighthouse core: what becomes of a station's angles once the pulse
processor has them, rule for rule.

Ported from the tag 2026.08 of crazyflie-firmware, each function naming its original:

- ``src/modules/src/lighthouse/lighthouse_core.c``: ``usePulseResult`` (calibration, the
  V2-to-V1 conversion, the active map, the throttle, the method), ``findOtherBaseStation``,
  ``usePulseResultCrossingBeams`` / ``usePulseResultSweeps``, ``updateSystemStatus`` (the
  ``bs*`` bitmaps and ``lighthouse.status`` every fifth second), ``lighthouseUpdateSystemType``,
  ``useCalibrationData`` and the ``lighthouse`` log group;
- ``src/modules/src/lighthouse/lighthouse_position_est.c``: the crossing beam
  (``estimatePositionCrossingBeams``), the sweeps (``estimatePositionSweepsLh1/Lh2``) and the yaw
  error (``estimateYaw``), each enqueued for the estimator;
- ``src/modules/src/lighthouse/lighthouse_throttle.c``: ``throttleLh2Samples``;
- ``src/utils/src/lighthouse/pulse_processor.c``: the result struct and its calls (calibration,
  clearing) are :class:`lhlink.estimate.pulse_v2.PulseResult`'s, the struct the v2 pulse
  processor writes;
- ``src/modules/src/estimator/estimator.c``: the trigger ``estimatorEnqueue`` fires for each
  measurement (:func:`trigger`).

The pulse processor writes a station's raw angles into the core's :class:`PulseResult` and says
which station completed (:meth:`LighthouseCoreV2.pulse_result`), as
:class:`lhlink.estimate.pulse_v2.PulseProcessorV2` given ``result`` does;
:meth:`LighthouseCoreV2.on_angles` does both for a source that hands over a station's
``(sensor, sweep)`` raw angles (the mock's ideal deck, the 2021 port
:class:`lhlink.estimate.frames.PulseProcessor`). Measurements leave through ``enqueue``;
the Kalman filter's state for the yaw error comes in through ``kalman_pose``. Nothing here
knows the mock or a link: the offline replays run the same code on a log.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .constants import LH1, LH2, N_SENSORS, N_SWEEPS, SENSOR_POSITIONS_M, lh2_plane_tilt
from .pulse_v2 import DEFAULT_MAX_N_BS, V1, V2, PulseResult, clear_outdated
from .rays import intersect, ray_directions
from .system import LighthouseSystem

SYSTEM_STATUS_UPDATE_INTERVAL_MS = 200  # lighthouse_core.c: FIFTH_SECOND
SYNC_FRAME_INTERVAL_MS = 1000
"""lighthouse_core.c: the deck sends a frame, a sync frame when it sees no light, at least
every second (the premise of its MAX_TIME_SINCE_LAST_FRAME_MS watchdog)."""
THROTTLE_EVALUATION_MS = 100  # lighthouse_throttle.c: evaluationIntervalMs
LH2_MAX_RATE = 50  # lighthouse.lh2maxRate's default, samples/s
RAND_MAX = 0x7FFFFFFF  # newlib's
STATUS_NOT_RECEIVING, STATUS_MISSING_DATA, STATUS_TO_ESTIMATOR = 0, 1, 2
SWEEP_ID_FIRST, SWEEP_ID_SECOND = 0, 1
MEASUREMENT_SOURCE_LIGHTHOUSE = 1  # stabilizer_types.h: MeasurementSourceLighthouse
POSITION_STD_M = 0.01  # estimatePositionCrossingBeams: ext_pos.stdDev
YAW_ERROR_STD = 0.01  # estimateYaw
SWEEP_STD_LH1 = 0.0004  # lighthouse.sweepStd
SWEEP_STD_LH2 = 0.001  # lighthouse.sweepStd2
MIN_INTERSECTION_VECTOR_LENGTH = np.float32(0.0001)  # lighthouse_geometry.c: YawDelta
F = np.float32


# the measurements the core enqueues (stabilizer_types.h)
@dataclass(frozen=True)
class SweepAngle:
    """``sweepAngleMeasurement_t``: one raw sweep angle of one sensor, for the EKF."""

    sensor: int
    base_station: int
    sweep: int
    t: float  # the light plane's nominal tilt: 0 (LH1), -/+ pi/6 (LH2's sweeps 0/1)
    angle: float  # raw: the pulse processor's angle, neither calibrated nor converted
    std: float


@dataclass(frozen=True)
class Position:
    """``positionMeasurement_t``: the crossing beam's position."""

    position: tuple[float, float, float]
    std: float
    source: int


@dataclass(frozen=True)
class YawError:
    """``yawErrorMeasurement_t``."""

    yaw_error: float
    std: float


Measurement = SweepAngle | Position | YawError


def trigger(m: Measurement) -> tuple[str, tuple]:
    """The event ``estimatorEnqueue`` fires for a measurement (estimator.c), with its payload:
    fired whether or not the estimator's queue took it."""
    if isinstance(m, SweepAngle):
        return "estSweepAngle", (m.sensor, m.base_station, m.sweep, m.t, m.angle)
    if isinstance(m, Position):
        return "estPosition", (m.source,)
    return "estYawError", (m.yaw_error,)


class NewlibRand:
    """``rand()`` as newlib has it (the firmware's C library): a 64-bit LCG seeded 1 at boot."""

    def __init__(self, seed: int = 1):
        self.state = seed

    def __call__(self) -> int:
        self.state = (self.state * 6364136223846793005 + 1) & ((1 << 64) - 1)
        return (self.state >> 32) & RAND_MAX


def c_float_to_int(value: float) -> int:
    """A float converted to ``int`` as the Cortex-M4 does (toward zero, saturating)."""
    return int(max(-2.0 ** 31, min(2.0 ** 31 - 1, float(value))))


class Throttle:
    """``throttleLh2Samples`` (lighthouse_throttle.c): LH2 station results thinned at random to
    about ``max_rate`` per second, all stations together, the discard probability set every
    100 ms from the rate since the last evaluation."""

    def __init__(self, rand: Callable[[], int] | None = None, max_rate: int = LH2_MAX_RATE):
        self.rand = rand or NewlibRand()
        self.max_rate = max_rate  # lighthouse.lh2maxRate (uint16)
        self.discard_probability = F(0.0)  # lighthouse.disProb
        self.previous_ms = 0
        self.next_ms = 0
        self.counter = 0
        self.threshold = 0

    def __call__(self, now_ms: int) -> bool:
        self.counter += 1
        if now_ms > self.next_ms:
            rate = F(1000.0) * F(self.counter) / F((now_ms - self.previous_ms) & 0xFFFFFFFF)
            max_rate = F(self.max_rate & 0xFFFF)
            self.discard_probability = F(0.0) if rate < max_rate else F(1.0) - max_rate / rate
            self.threshold = c_float_to_int(float(F(RAND_MAX) * self.discard_probability))
            self.previous_ms = now_ms
            self.counter = 0
            self.next_ms = now_ms + THROTTLE_EVALUATION_MS
        return self.rand() > self.threshold


def find_other_base_station(valid: np.ndarray, bs: int, n_bs: int) -> int | None:
    """findOtherBaseStation: from the next station up, wrapping, the first whose sensor 0 has
    both V1 angles. Its loop tests ``candidate != baseStation`` before wrapping, so station 0
    reaches itself (and pairs with itself when no other has angles); where the firmware would
    then spin forever (station 0's sensor 0 not valid either) this gives up after one turn."""
    candidate = bs + 1
    for _ in range(n_bs + 1):
        if candidate == bs:
            return None
        if candidate >= n_bs:
            candidate = 0
        if valid[V1, candidate, 0] == N_SWEEPS:
            return candidate
        candidate += 1
    return None


def crossing_beam_v1(v1_angles: np.ndarray, system: LighthouseSystem, bs1: int, bs2: int):
    """lighthouseGeometryGetPositionFromRayIntersection for each sensor, from V1 angles
    ``(2 stations, sensor, 2)``: ``(position (sensor, 3), delta (sensor,), ok (sensor,))``."""
    ray1 = ray_directions(v1_angles[0], system.rotations[bs1])
    ray2 = ray_directions(v1_angles[1], system.rotations[bs2])
    return intersect(system.origins[bs1], ray1, system.origins[bs2], ray2)


def crossing_beam_mean(position: np.ndarray, delta: np.ndarray, used: np.ndarray):
    """estimatePositionCrossingBeams's average: the sensors summed in order in float32, divided
    by their count; a position only when all four are used. ``(position, delta)`` or None."""
    if not used.all():
        return None
    total, delta_sum = np.zeros(3, F), F(0.0)
    for s in range(N_SENSORS):
        total = total + position[s]
        delta_sum = delta_sum + delta[s]
    n = F(N_SENSORS)
    return total / n, delta_sum / n


def _dot(a, b) -> np.float32:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]], F)


def yaw_delta(ipv: np.ndarray, spv: np.ndarray, n: np.ndarray) -> np.float32 | None:
    """lighthouseGeometryYawDelta: the signed angle from the sensors' diagonal to the rays'."""
    spvn, ipvn = np.sqrt(_dot(spv, spv)), np.sqrt(_dot(ipv, ipv))
    if ipvn < MIN_INTERSECTION_VECTOR_LENGTH:
        return None
    a = _dot(spv, ipv) / (spvn * ipvn)
    if a > F(1.0):  # rounding; compared as C does, so NaN goes on as NaN
        a = F(1.0)
    if a < F(-1.0):
        a = F(-1.0)
    delta = np.arccos(a)
    return -delta if _dot(n, _cross(spv, ipv)) > F(0.0) else delta


def yaw_error(v1_corrected: np.ndarray, origin: np.ndarray, rotation: np.ndarray,
              cf_pos: np.ndarray, R: np.ndarray) -> np.float32 | None:
    """estimateYawDeltaOneBaseStation: one station's rays of all four sensors (their V1 corrected
    angles, valid or not, as the firmware reads them) met with the deck's plane at the filter's
    position ``cf_pos`` and rotation ``R``; the mean of the two diagonals' yaw deltas."""
    rays = ray_directions(v1_corrected, rotation)
    n = np.array([R[0, 2], R[1, 2], R[2, 2]], F)
    origin = np.asarray(origin, F)
    lp = origin - cf_pos
    points = np.empty((N_SENSORS, 3), F)
    for s in range(N_SENSORS):  # lighthouseGeometryIntersectionPlaneVector
        p = -_dot(rays[s], n)
        if p == F(0.0):
            return None
        points[s] = origin + rays[s] * (_dot(n, lp) / p)
    sensors = cf_pos + SENSOR_POSITIONS_M @ R.T  # lighthouseGeometryGetSensorPosition
    d1 = yaw_delta(points[3] - points[0], sensors[3] - sensors[0], n)
    d2 = yaw_delta(points[2] - points[1], sensors[2] - sensors[1], n)
    if d1 is None or d2 is None:
        return None
    return (d1 + d2) / F(2.0)


class LighthouseCoreV2:
    """lighthouse_core.c and lighthouse_position_est.c from a pulse processor's results on.

    ``enqueue(measurement)`` is ``estimatorEnqueue``; ``kalman_pose()`` gives the Kalman
    filter's position and rotation matrix (``estimatorKalmanGetEstimatedPos/Rot``), None
    without one (then no yaw error). ``set_system`` tells it what the Lighthouse memory holds.
    """

    def __init__(self, n_bs: int = DEFAULT_MAX_N_BS,
                 enqueue: Callable[[Measurement], None] | None = None,
                 kalman_pose: Callable[[], tuple | None] | None = None,
                 rand: Callable[[], int] | None = None):
        self.n_bs = n_bs
        self.enqueue = enqueue or (lambda m: None)
        self.kalman_pose = kalman_pose or (lambda: None)
        self.result = PulseResult(n_bs)
        self.received_bs_sweep = np.zeros(n_bs, bool)  # pulseProcessor_t.receivedBsSweep
        self.system: LighthouseSystem | None = None
        self.geo_valid = self.cal_valid = 0  # baseStationGeoValidMap, baseStationCalibValidMap
        self.method = 1  # lighthouse.method
        self.enable_estimator = 1  # lighthouse.fwdToEstimator
        self.sweep_std, self.sweep_std_lh2 = SWEEP_STD_LH1, SWEEP_STD_LH2
        self.throttle = Throttle(rand)
        self.system_type = self.previous_system_type = LH2  # lighthouse.systemType
        # the bitmaps: the working sets (_ws) become the logged ones every fifth second
        everyone = (1 << n_bs) - 1
        self.available = everyone  # lighthouseCoreInit
        self.available_ws = self.received = self.received_ws = self.active = self.active_ws = 0
        self.calib_confirmed = self.calib_updated = 0
        self.calib_status_reset = 0  # lighthouse.bsCalibReset
        self.status = self.status_ws = STATUS_NOT_RECEIVING
        self.next_status_ms = 0
        self.position_log = np.zeros(3, F)  # lighthouse.x/y/z
        self.delta_log = F(0.0)  # lighthouse.delta
        self.pulse_width = [0] * N_SENSORS  # lighthouse.width0-3
        self.uart_synchronized = 0  # lighthouse.comSync
        self._last_frame_ms: int | None = None
        self._previous_was_sync = False

    def set_system(self, system: LighthouseSystem, geo_valid: int, cal_valid: int) -> None:
        """The geometry and calibration the Crazyflie holds, and which of them are valid
        (``lighthousePositionGeometryDataUpdated``, ``lighthousePositionCalibrationDataWritten``:
        only the first ``n_bs`` stations have room)."""
        mask = (1 << self.n_bs) - 1
        self.system, self.geo_valid, self.cal_valid = system, geo_valid & mask, cal_valid & mask

    # the task loop: frames from the deck
    def frame(self, now_ms: int, sensor: int | None = None, width: int = 0) -> None:
        """A (non-sync) frame read from the UART, before the pulse processor takes it: the
        pulse width logged, the system type applied (``lighthouseUpdateSystemType``); after
        the processor: call :meth:`frame_done`."""
        self.uart_synchronized = 1
        self._previous_was_sync = False
        if sensor is not None:
            self.pulse_width[sensor] = width
        self.update_system_type()

    def frame_done(self, now_ms: int) -> None:
        """The end of one frame's pass of the task loop: updateSystemStatus."""
        self._last_frame_ms = now_ms
        self.update_system_status(now_ms)

    def idle(self, now_ms: int) -> None:
        """Time passing without frames: the deck's sync frame once a second (two in a row clear
        every station's angles, ``pulseProcessorAllClear``), each ending a pass of the loop."""
        if self._last_frame_ms is None:
            self._last_frame_ms = now_ms
        if now_ms - self._last_frame_ms < SYNC_FRAME_INTERVAL_MS:
            return
        self.uart_synchronized = 1
        if self._previous_was_sync:
            self.result.all_clear()
        self._previous_was_sync = True
        self.frame_done(now_ms)

    def resume(self, now_ms: int) -> None:
        """Frames again after a pause the deck did not have (its simulation skipped): no sync
        frame for it."""
        self._last_frame_ms = now_ms

    def update_system_type(self) -> None:
        """lighthouseUpdateSystemType: which stations are available (V1: two), and a cleared
        state when the type changed (the Crazyflie's memory of geometry and calibration is the
        caller's to clear)."""
        if self.system_type == LH1:
            self.available_ws = 3
        elif self.system_type == LH2:
            self.available_ws |= (1 << self.n_bs) - 1
        else:
            return
        if self.previous_system_type != self.system_type:
            self.previous_system_type = self.system_type
            self.received_bs_sweep[:] = False

    def update_system_status(self, now_ms: int) -> None:
        """updateSystemStatus: every fifth second the working bitmaps become the logged ones."""
        if now_ms > self.next_status_ms:
            self.available = self.available_ws
            self.received, self.received_ws = self.received_ws, 0
            self.active, self.active_ws = self.active_ws, 0
            self.status, self.status_ws = self.status_ws, STATUS_NOT_RECEIVING
            if self.calib_status_reset:
                self.calib_status_reset = 0
                self.calib_updated = 0
            self.next_status_ms = now_ms + SYSTEM_STATUS_UPDATE_INTERVAL_MS

    def use_calibration_data(self, bs: int, new_uid: int, new_valid: bool, current_uid: int,
                             current_valid: bool) -> bool:
        """useCalibrationData for a station whose OOTX calibration frame decoded: confirmed; if
        it differs from what the Crazyflie holds (uid or validity), whether to store it, and
        ``bsCalUd`` says it replaced a valid one."""
        self.calib_confirmed |= 1 << bs
        if new_uid != current_uid or new_valid != current_valid:
            self.calib_updated = _modify_bit(self.calib_updated, bs, current_valid)
            return True
        return False

    # a station's angles
    def on_angles(self, bs: int, now_us: int, raw: np.ndarray) -> None:
        """A pulse processor's station done: its ``(sensor, sweep)`` raw angles (NaN: missed)
        into the result struct as the v2 (LH2) or v1 processor writes them, then
        ``usePulseResult`` for its second sweep. Stations past ``n_bs`` have no room."""
        if bs >= self.n_bs:
            return
        raw = np.asarray(raw, F)
        if self.system_type == LH1:
            self.result.set_lh1(bs, raw)
        else:
            self.result.set_lh2(bs, raw, now_us)
        self.pulse_result(bs, SWEEP_ID_SECOND, now_us // 1000)

    def pulse_result(self, bs: int, sweep_id: int, now_ms: int) -> None:
        """usePulseResult."""
        bit = 1 << bs
        self.received_ws |= bit
        if sweep_id != SWEEP_ID_SECOND:
            return
        if self._apply_calibration(bs):
            if self.result.measurement_type == LH2:
                self.result.convert_v2_to_v1()  # convertV2AnglesToV1Angles
            # (locSrvSendLighthouseAngle: the angle stream, crtp_localization_service.c)
            if self.geo_valid & bit:
                self.active_ws |= bit
                use = self.throttle(now_ms) if self.result.measurement_type == LH2 else True
                if use:
                    if self.method == 0:
                        self._crossing_beams(bs)
                    elif self.method == 1:
                        self._sweeps(bs)
        self.status_ws = STATUS_TO_ESTIMATOR if self.active_ws else STATUS_MISSING_DATA

    def _apply_calibration(self, bs: int) -> bool:
        """pulseProcessorApplyCalibration with the calibration the Crazyflie holds for ``bs``."""
        system = self.system
        if system is None or not self.cal_valid >> bs & 1:
            return self.result.apply_calibration(bs, None)
        return self.result.apply_calibration(bs, system.calibrations[bs])

    def _crossing_beams(self, bs: int) -> None:
        """usePulseResultCrossingBeams (method 0)."""
        clear_outdated(self.received_bs_sweep, self.result, bs)
        if self.system_type == LH1:
            other = 0 if bs == 1 else None
        else:
            other = find_other_base_station(self.result.valid, bs, self.n_bs)
        if other is None:
            return
        # lighthousePositionEstimatePoseCrossingBeams
        if self.geo_valid >> bs & 1 and self.geo_valid >> other & 1:
            self._estimate_crossing_beams(bs, other)
            self._estimate_yaw(bs)
        else:
            self.delta_log = F(0.0)
        self.result.clear(bs)  # pulseProcessorProcessed
        self.result.clear(other)

    def _estimate_crossing_beams(self, bs1: int, bs2: int) -> None:
        """estimatePositionCrossingBeams: the four sensors' ray intersections, averaged."""
        r = self.result
        used = (r.valid[V1, bs1] == N_SWEEPS) & (r.valid[V1, bs2] == N_SWEEPS)
        found = None
        if used.all() and self.system is not None:
            position, delta, ok = crossing_beam_v1(r.corrected[V1, [bs1, bs2]], self.system,
                                                   bs1, bs2)
            found = crossing_beam_mean(position, delta, ok)
        if found is None:
            self.delta_log = F(0.0)
            return
        position, self.delta_log = found
        self.position_log = position
        if self.enable_estimator and np.isfinite(position).all():
            x, y, z = (float(v) for v in position)
            self.enqueue(Position((x, y, z), POSITION_STD_M, MEASUREMENT_SOURCE_LIGHTHOUSE))

    def _sweeps(self, bs: int) -> None:
        """usePulseResultSweeps (method 1)."""
        clear_outdated(self.received_bs_sweep, self.result, bs)
        if self.geo_valid >> bs & 1:  # lighthousePositionEstimatePoseSweeps
            self._estimate_sweeps(bs)
            self._estimate_yaw(bs)
        self.result.clear(bs)

    def _estimate_sweeps(self, bs: int) -> None:
        """estimatePositionSweepsLh1/Lh2: each sensor with both sweeps gives its raw angles,
        a zero angle skipped."""
        if not self.enable_estimator:
            return
        r = self.result
        lh2 = r.measurement_type == LH2
        which, std = (V2, self.sweep_std_lh2) if lh2 else (V1, self.sweep_std)
        tilt = float(lh2_plane_tilt()) if lh2 else 0.0
        for sensor in range(N_SENSORS):
            if r.valid[which, bs, sensor] != N_SWEEPS:
                continue
            for sweep in range(N_SWEEPS):
                angle = float(r.angles[which, bs, sensor, sweep])
                if angle != 0:
                    t = (tilt if sweep else -tilt) if lh2 else 0.0
                    self.enqueue(SweepAngle(sensor, bs, sweep, t, angle, std))

    def _estimate_yaw(self, bs: int) -> None:
        """estimateYaw: the yaw error from one station's rays at the filter's pose."""
        pose = self.kalman_pose()
        system = self.system
        if not self.enable_estimator or pose is None or system is None:
            return
        cf_pos, R = (np.asarray(v, F) for v in pose)
        error = yaw_error(self.result.corrected[V1, bs], system.origins[bs],
                          system.rotations[bs], cf_pos, R)
        if error is not None:
            self.enqueue(YawError(float(error), YAW_ERROR_STD))

    # the lighthouse log group
    def _width(self, sensor: int) -> Callable[[], int]:
        return lambda: self.pulse_width[sensor]

    def _position(self, axis: int) -> Callable[[], float]:
        return lambda: float(self.position_log[axis])  # (position_log is replaced, not updated)

    def log_values(self) -> dict[str, Callable[[], float | int]]:
        """Every ``lighthouse.*`` log variable this part of the firmware defines, by name, with
        what it reads (2026.08's LOG_GROUP(lighthouse) of lighthouse_core.c,
        lighthouse_position_est.c and lighthouse_throttle.c). ``validAngles`` is the V1
        processor's quality (the V2 one is 0 in 2026.08): 0 here."""
        r = self.result
        out: dict[str, Callable[[], float | int]] = {}
        for bs in (0, 1):
            for sweep, axis in enumerate("xy"):
                out[f"rawAngle{bs}{axis}"] = _reader(r.angles, (V1, bs, 0, sweep))
                out[f"angle{bs}{axis}"] = _reader(r.corrected, (V1, bs, 0, sweep))
                for s in (1, 2, 3):
                    out[f"angle{bs}{axis}_{s}"] = _reader(r.corrected, (V1, bs, s, sweep))
                out[f"rawAngle{bs}{axis}lh2"] = _reader(r.angles, (V2, bs, 0, sweep))
                out[f"angle{bs}{axis}_0lh2"] = _reader(r.corrected, (V2, bs, 0, sweep))
        for s in range(N_SENSORS):
            out[f"width{s}"] = self._width(s)
        for i, axis in enumerate("xyz"):
            out[axis] = self._position(i)
        out.update({
            "validAngles": lambda: 0,
            "comSync": lambda: self.uart_synchronized,
            "bsAvailable": lambda: self.available,
            "bsReceive": lambda: self.received,
            "bsActive": lambda: self.active,
            "bsCalUd": lambda: self.calib_updated,
            "bsCalCon": lambda: self.calib_confirmed,
            "status": lambda: self.status,
            "delta": lambda: float(self.delta_log),
            "bsGeoVal": lambda: self.geo_valid,
            "bsCalVal": lambda: self.cal_valid,
            "disProb": lambda: float(self.throttle.discard_probability),
        })
        return out


def _reader(array: np.ndarray, index: tuple) -> Callable[[], float]:
    """A log variable reading one element of an array the core updates in place."""
    return lambda: float(array[index])


def _modify_bit(bitmap: int, index: int, value: bool) -> int:
    return bitmap | (1 << index) if value else bitmap & ~(1 << index)
