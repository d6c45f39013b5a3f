"""Replay the Crazyflie's EKF over a recorded log: its IMU samples and raw Lighthouse sweeps.

The firmware's Kalman task, on the log's clock (estimator_kalman.c ``kalmanTask``, one pass a
millisecond): every pass adds process noise, every 10 ms (on the grid of the first logged IMU
sample) a pass predicts with the IMU samples since the last prediction (``fixedFrequency`` logs
``gyro.*`` in deg/s and ``acc.*`` in g at 100 Hz), and each logged sweep is a scalar update in
the pass that takes it, predicted through the calibration model of the station's rotor; the
attitude error is folded into the reference at the end of the pass (:func:`.ekf.pass_start`
orders a pass). The estimate reported is the state each prediction's pass leaves, the state a
log sample reads. A station frame with all four sensors also gives a yaw-error update from its
rays, as the firmware derives it.

A firmware 2026.08 log holds no ``lhAngle``: its sweeps are the ``estSweepAngle`` events (raw
angles, as the filter took them, each in the first pass after its time: the queue is read once
a pass), and its yaw errors the ``estYawError`` events where logged, else worked out per station
frame as 2026.08 does, from the state before the frame's sweeps (:mod:`.replay_v2`,
:mod:`.lighthouse_core_v2`).

Whether the Crazyflie was flying (the filter's ``quadIsFlying``; 2026.08 reads
``supervisorIsFlying()``) is, on a 2026.08 log, ``sys.isFlying`` where ``fixedFrequency`` logs
it; otherwise it is recognised from the motors' vibration in the accelerometer (0.5 s windows
with a standard deviation above 8 mg).

Each prediction takes the IMU samples logged since the last one. A Crazyflie's filter averages
every sample of its 1 kHz IMU between predictions (``axis3fSubSampler``) while the log holds one
in ten, so with IMU noise the replay's inputs differ from the filter's by that noise and the
replay follows the onboard estimate closely, not exactly. The mock's filter takes one IMU
sample per prediction, at the card's 100 Hz samples: with its IMU noise off the logged samples
are the filter's inputs and the replay of the mock's log follows its estimates but for float
rounding.
"""
from __future__ import annotations

import math

import numpy as np

from lhlink.protocol.lighthouse_mem import MAX_STATIONS
from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from .calibration import lh2_to_lh1
from .constants import GRAVITY, LH1, LH2, N_SENSORS, SENSOR_POSITIONS_M
from .ekf import SENSOR_BODY, Ekf, EkfParams, OutlierFilter, ekf_models, pass_start
from .rays import ray_directions
from .crossing_beam_replay import _latest, angle_events, correct_angles, processing_cycles
from . import replay_v2
from .lighthouse_core_v2 import YAW_ERROR_STD, yaw_error
from .series import EKF, EstimateSeries, onboard
from .system import LighthouseSystem

FLYING_ACC_STD_G = 0.008
FLYING_WINDOW_SAMPLES = 50


def compare_to_onboard(est: EstimateSeries, log: UsdLog) -> dict:
    """How far the replayed EKF is from the estimates the Crazyflie logged (interpolated at the
    replay's times): the report of ``lhlink replay --estimator ekf``."""
    logged = onboard(log)
    at = np.stack([np.interp(est.t_ms, logged.t_ms, logged.position[:, k]) for k in range(3)], -1)
    diff = np.linalg.norm(est.position - at, axis=1)
    return {EKF: {"n": int(len(est.t_ms)), "onboard_kind": logged.kind,
                  "median_diff_to_onboard_m": float(np.median(diff)),
                  "max_diff_to_onboard_m": float(diff.max())}}


def imu_samples(log: UsdLog):
    if "fixedFrequency" not in log or not all(f"{g}.{a}" in log["fixedFrequency"].fields
                                              for g in ("gyro", "acc") for a in "xyz"):
        raise EstimatorInputError("the log has no IMU samples (gyro.* and acc.* in fixedFrequency); "
                                  "the EKF needs them")
    ff = log["fixedFrequency"]
    gyro = np.stack([ff[f"gyro.{a}"] for a in "xyz"], -1).astype(np.float64)
    acc = np.stack([ff[f"acc.{a}"] for a in "xyz"], -1).astype(np.float64)
    return ff.timestamp_ms, gyro, acc


IS_FLYING = "sys.isFlying"  # supervisor.c's LOG_ADD_CORE(isFlying): supervisorIsFlying()


def flying(log: UsdLog, acc_g: np.ndarray) -> np.ndarray:
    """Whether a 2026.08 Crazyflie was flying at each IMU sample: ``sys.isFlying`` where logged
    beside the samples, else from the accelerometer's vibration (:func:`flying_flags`)."""
    ff = log["fixedFrequency"]
    if IS_FLYING in ff.fields:
        return np.asarray(ff[IS_FLYING]) != 0
    return flying_flags(acc_g)


def flying_flags(acc_g: np.ndarray) -> np.ndarray:
    """Motors on, from the accelerometer's vibration, per IMU sample."""
    n = len(acc_g)
    w = FLYING_WINDOW_SAMPLES
    flags = np.zeros(n, bool)
    for start in range(0, n, w):
        chunk = acc_g[start:start + w]
        flags[start:start + w] = len(chunk) > 5 and chunk.std(axis=0).max() > FLYING_ACC_STD_G
    return flags


WARM_START_S = 2.0
"""The onboard filter had converged long before logging started: the replay starts from the
state a first pass over the log's first seconds reaches, not from the reset state."""


def replay_ekf(log: UsdLog, system: LighthouseSystem, params: EkfParams | None = None,
               dtype=np.float32, yaw_updates: bool = True,
               warm_start_s: float = WARM_START_S) -> EstimateSeries:
    """The filter's position at every prediction (100 Hz), in float64."""
    params = params or EkfParams()
    inputs = _Inputs(log, system, dtype, yaw_updates)
    ekf = Ekf(params, dtype)
    if warm_start_s:
        _run(inputs, params, ekf, until_s=warm_start_s)
        primed = (ekf.S.copy(), ekf.q.copy(), ekf.R.copy(), ekf.P.copy())
        ekf = Ekf(params, dtype)
        ekf.S, ekf.q, ekf.R, ekf.P = primed
    return _run(inputs, params, ekf)


class _Inputs:
    """What the filter reads from a log, prepared once for the warm-start and the main pass."""

    def __init__(self, log: UsdLog, system: LighthouseSystem, dtype, yaw_updates: bool):
        t_imu, self.gyro_dps, self.acc_g = imu_samples(log)
        self.v2: replay_v2.Measurements | None = None
        if replay_v2.is_v2_log(log):
            self._v2_inputs(log, system, t_imu, yaw_updates)
            return
        a = angle_events(log)
        self.angle_t_ms = a.timestamp_ms
        self.system = system
        self.flying = flying_flags(self.acc_g)
        self.models = ekf_models(system)
        self.imu_ms = np.floor(t_imu).astype(np.int64)
        self.angle_ms = np.floor(a.timestamp_ms).astype(np.int64)
        self.cycle = processing_cycles(a.timestamp_raw)
        self.sensor, self.station, self.sweep = (a[k].astype(np.int64)
                                                 for k in ("sensor", "basestation", "sweep"))
        self.raw = np.asarray(a["angle"], np.float64)
        self.rays = _station_rays(log, system, self.cycle, dtype) if yaw_updates else {}

    def _v2_inputs(self, log: UsdLog, system: LighthouseSystem, t_imu, yaw_updates: bool) -> None:
        m = self.v2 = replay_v2.measurements(log, system)
        self.system, self.yaw_updates = system, yaw_updates
        self.angle_t_ms = m.t_ms[m.station >= 0]
        self.flying = flying(log, self.acc_g)
        self.models = ekf_models(system)
        self.imu_ms = np.floor(t_imu).astype(np.int64)
        # estimatorEnqueue's measurements wait in the queue for the Kalman task's next 1 ms loop
        # (estimator_kalman.c: updateQueuedMeasurements after that loop's prediction)
        self.angle_ms = np.ceil(m.t_ms).astype(np.int64)
        self.cycle = np.zeros(len(m.t_ms), np.int64)  # no 2021 yaw cycles
        self.sensor, self.station, self.sweep, self.raw = m.sensor, m.station, m.sweep, m.angle
        self.rays = {}


def _run(inp: _Inputs, params: EkfParams, ekf: Ekf, until_s: float | None = None) -> EstimateSeries:
    system = inp.system
    # the sweeps' outlier filter, one for every station (estimator_kalman.c's
    # sweepOutlierFilterState); the configured stations' sweeps are the ones used
    gate, stations = OutlierFilter(), set(system.stations)
    std = params.sweep_std_lh1 if system.system_type == LH1 else params.sweep_std_lh2
    imu_ms, angle_ms, models = inp.imu_ms, inp.angle_ms, inp.models
    start = int(min(imu_ms[0], angle_ms[0]))
    end = int(max(imu_ms[-1], angle_ms[-1]))
    if until_s is not None:
        end = min(end, start + int(until_s * 1000))
    out_t, out_p, out_q = [], [], []
    k_imu = k_ang = 0
    pose = None  # 2026.08: the filter's pose when the current station frame began
    interval = params.predict_interval_ms
    # the predictions on the grid of the first IMU sample, that one the first
    last_noise, last_predict = start, int(imu_ms[0]) - interval
    pending = []  # IMU samples since the last prediction
    frame: set[int] = set()  # stations seen in the current processing cycle
    current_cycle = -1
    # walk the Kalman task's passes that have something to do: predictions, sweeps
    ticks = np.unique(np.concatenate([np.arange(int(imu_ms[0]), end + 1, interval),
                                      angle_ms[angle_ms <= end]]))
    for tick in ticks:
        while k_imu < len(imu_ms) and imu_ms[k_imu] <= tick:
            pending.append(k_imu)
            k_imu += 1
        prediction = None
        if tick - last_predict >= interval and pending:
            g = np.radians(inp.gyro_dps[pending].mean(axis=0))
            acc = inp.acc_g[pending].mean(axis=0) * GRAVITY
            prediction = (acc, g, (tick - last_predict) / 1000, bool(inp.flying[pending[-1]]))
            last_predict = tick
            pending = []
        last_noise = pass_start(ekf, int(tick), int(last_noise), prediction)
        while k_ang < len(angle_ms) and angle_ms[k_ang] <= tick:
            i = k_ang
            k_ang += 1
            if inp.v2 is not None:
                pose = _v2_measurement(inp, ekf, gate, stations, std, i, pose, float(tick))
                continue
            sid = int(inp.station[i])
            if sid not in stations or inp.raw[i] == 0:
                continue
            if inp.cycle[i] != current_cycle:
                for seen in frame:
                    if (current_cycle, seen) in inp.rays:
                        _yaw_update(ekf, inp.rays[current_cycle, seen], system.origins[seen],
                                    params.yaw_error_std)
                frame, current_cycle = set(), inp.cycle[i]
            frame.add(sid)
            origin, rot, model, tilt = models[sid, int(inp.sweep[i])]
            ekf.update_sweep(SENSOR_BODY[inp.sensor[i]], origin, rot, model, tilt, inp.raw[i], std,
                             gate, float(tick))
        ekf.finalize_supervised()
        if prediction is not None:  # the state the pass leaves, as the log reads it
            out_t.append(tick)
            out_p.append(ekf.position)
            out_q.append(ekf.q[[1, 2, 3, 0]])  # the filter keeps w, x, y, z
    return EstimateSeries(EKF, np.asarray(out_t, np.float64), np.asarray(out_p, np.float64), None,
                          inp.angle_t_ms, np.asarray(out_q, np.float64).reshape(-1, 4))


def _v2_measurement(inp: _Inputs, ekf: Ekf, gate: OutlierFilter, stations: set, std: float,
                    i: int, pose, now_ms: float):
    """One measurement of a 2026.08 log: a logged yaw error, or a sweep (and, at a station
    frame's end when no yaw error was logged, the yaw error 2026.08 derives from the pose the
    filter had before the frame, its sweeps still queued); the pose to keep."""
    m = inp.v2
    assert m is not None
    if m.station[i] < 0:
        if inp.yaw_updates:
            ekf.update_yaw_error(float(m.yaw[i]), YAW_ERROR_STD)
        return pose
    sid = int(m.station[i])
    if pose is None:
        pose = (ekf.S[:3].copy(), ekf.R.copy())
    if sid in stations and m.angle[i] != 0:
        origin, rot, model, tilt = inp.models[sid, int(m.sweep[i])]
        ekf.update_sweep(SENSOR_BODY[m.sensor[i]], origin, rot, model, tilt, m.angle[i], std,
                         gate, now_ms)
    if not m.frame_end[i]:
        return pose
    if inp.yaw_updates and not m.yaw_logged and sid in stations:
        error = yaw_error(m.v1[i], inp.system.origins[sid], inp.system.rotations[sid], *pose)
        if error is not None:
            ekf.update_yaw_error(float(error), YAW_ERROR_STD)
    return None


def _station_rays(log: UsdLog, system: LighthouseSystem, cycle: np.ndarray, dtype) -> dict:
    """World-frame rays of every (cycle, station) with all four sensors' two sweeps.

    They depend on the logged angles only, so they are computed for the whole
    log at once; the filter's state enters only where they meet the deck.
    """
    a = log["lhAngle"]
    corrected = correct_angles(log, system, dtype)
    station = a["basestation"].astype(np.int64)
    group = cycle * MAX_STATIONS + station
    slot = a["sensor"].astype(np.int64) * 2 + a["sweep"].astype(np.int64)
    keys, inverse = np.unique(group, return_inverse=True)
    values, seen = _latest(corrected, inverse, len(keys), slot, 2 * N_SENSORS, dtype)
    full = seen.all(axis=1) & ~np.isnan(values).any(axis=1)
    pairs = values[full].reshape(-1, N_SENSORS, 2)
    stations = (keys[full] % MAX_STATIONS).astype(np.int64)
    if system.system_type == LH2:
        pairs = lh2_to_lh1(pairs, dtype)
    out = ray_directions(pairs, system.rotations[stations][:, None], dtype).astype(np.float64)
    return {(int(k // MAX_STATIONS), int(k % MAX_STATIONS)): r for k, r in zip(keys[full], out)}


def _yaw_update(ekf: Ekf, rays: np.ndarray, origin, std: float) -> None:
    """Yaw error from one station's four rays: where they cross the deck's plane vs the sensors."""
    R = ekf.R.astype(np.float64)
    n, pos = R[:, 2], ekf.position.astype(np.float64)
    origin = np.asarray(origin, np.float64)
    denom = rays @ n
    if np.any(np.abs(denom) < 1e-6):
        return
    hits = origin + rays * (((pos - origin) @ n) / denom)[:, None]
    sensors = pos + SENSOR_POSITIONS_M.astype(np.float64) @ R.T
    deltas = []
    for a_, b_ in ((3, 0), (2, 1)):
        ip, sp = hits[a_] - hits[b_], sensors[a_] - sensors[b_]
        cross = (ip[1] * sp[2] - ip[2] * sp[1], ip[2] * sp[0] - ip[0] * sp[2],
                 ip[0] * sp[1] - ip[1] * sp[0])
        deltas.append(math.atan2(float(np.dot(cross, n)), float(sp @ ip)))
    ekf.update_yaw_error((deltas[0] + deltas[1]) / 2, std)
    ekf.finalize()
