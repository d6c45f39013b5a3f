"""The Crazyflie's error-state extended Kalman filter (Mueller, Hehn, D'Andrea), fed sweep angles.

State: position (world), velocity (body), attitude error; a reference
quaternion carries the attitude and absorbs the error after every update
(the covariance is rotated with it). Prediction integrates gyroscope and
accelerometer samples at 100 Hz; process noise is added every 1 ms tick;
each Lighthouse sweep is a scalar update through the sweep-angle measurement
model (``measurement.predict``), gated by the firmware's Lighthouse outlier
filter. Written from the firmware's documented design; every parameter is
named and defaults to the firmware's value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .arm_math import arm_sin_scalar
from .calibration import scalar_model
from .constants import GRAVITY, SENSOR_POSITIONS_M
from .measurement import plane_tilt, rotor_rotation
from .system import LighthouseSystem

X, Y, Z, PX, PY, PZ, D0, D1, D2 = range(9)
MAX_COVARIANCE = 100.0
MIN_COVARIANCE = 1e-6
SENSOR_BODY = [tuple(float(v) for v in p) for p in SENSOR_POSITIONS_M]
"""The deck's sensors in the body frame, as the filter's scalar path uses them."""
MAX_POSITION_M = 100.0  # kalman_supervisor.c's kalman.maxPos
MAX_VELOCITY_MPS = 10.0  # kalman_supervisor.c's kalman.maxVel
EPS = 1e-6
_DIAGONAL = np.diag_indices(9)
_STATE_LIMITS = np.array([MAX_POSITION_M] * 3 + [MAX_VELOCITY_MPS] * 3)


@dataclass
class EkfParams:
    std_initial_position_xy: float = 100.0
    std_initial_position_z: float = 1.0
    std_initial_velocity: float = 0.01
    std_initial_attitude_rollpitch: float = 0.01
    std_initial_attitude_yaw: float = 0.01
    proc_noise_acc_xy: float = 0.5
    proc_noise_acc_z: float = 1.0
    proc_noise_vel: float = 0.0
    proc_noise_pos: float = 0.0
    proc_noise_att: float = 0.0
    meas_noise_gyro_rollpitch: float = 0.1  # rad/s
    meas_noise_gyro_yaw: float = 0.1  # rad/s
    initial_x: float = 0.0
    initial_y: float = 0.0
    initial_z: float = 0.0
    initial_yaw: float = 0.0
    attitude_reversion: float = 0.001
    sweep_std_lh1: float = 0.0004  # rad (lighthouse.sweepStd)
    sweep_std_lh2: float = 0.001  # rad (lighthouse.sweepStd2)
    yaw_error_std: float = 0.01  # rad
    predict_interval_ms: int = 10  # 100 Hz

    def tunable(self) -> dict:
        """The noise parameters a tuning search varies, with their values."""
        return {k: getattr(self, k) for k in ("proc_noise_acc_xy", "proc_noise_acc_z",
                                              "meas_noise_gyro_rollpitch", "meas_noise_gyro_yaw",
                                              "sweep_std_lh1", "sweep_std_lh2")}


# the firmware's Lighthouse outlier filter: a window that opens on good samples
_LH_MS_PER_FRAME = 1000 // 120
_MIN_WINDOW_MS, _MAX_WINDOW_MS = -2 * _LH_MS_PER_FRAME, 5 * _LH_MS_PER_FRAME
_BAD_CHANGE_MS, _GOOD_CHANGE_MS = -_LH_MS_PER_FRAME, _LH_MS_PER_FRAME // 2
_MAX_ERROR_M = 0.05


@dataclass
class OutlierFilter:
    opening_ms: float = 0.0
    window_ms: float = _MIN_WINDOW_MS

    def validate(self, distance_m: float, angle_error: float, now_ms: float) -> bool:
        good = abs(distance_m * angle_error) < _MAX_ERROR_M
        if good:
            self.window_ms = min(self.window_ms + _GOOD_CHANGE_MS, _MAX_WINDOW_MS)
        else:
            self.window_ms = max(self.window_ms + _BAD_CHANGE_MS, _MIN_WINDOW_MS)
        closed = now_ms < self.opening_ms
        self.opening_ms = now_ms + self.window_ms
        return good if closed else True


@dataclass
class Ekf:
    params: EkfParams = field(default_factory=EkfParams)
    dtype: type[np.floating] = np.float32

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        p, f = self.params, self.dtype
        self.S = np.zeros(9, f)
        self.S[[X, Y, Z]] = [p.initial_x, p.initial_y, p.initial_z]
        half = f(p.initial_yaw / 2)
        self.q0 = np.array([_cos(half, f), 0, 0, _sin(half, f)], f)
        self.q = self.q0.copy()
        self.R = np.eye(3, dtype=f)
        self.P = np.zeros((9, 9), f)
        diag = [p.std_initial_position_xy] * 2 + [p.std_initial_position_z] + \
            [p.std_initial_velocity] * 3 + [p.std_initial_attitude_rollpitch] * 2 + \
            [p.std_initial_attitude_yaw]
        self.P[np.diag_indices(9)] = np.square(np.asarray(diag, f))
        self.updated = False
        pn = lambda a, b, c, dt: (a * dt * dt + b * dt + c) ** 2  # noqa: E731
        dt = 0.001  # process noise is added every 1 ms loop tick
        self._noise_per_ms = np.array(
            [pn(p.proc_noise_acc_xy, p.proc_noise_vel, p.proc_noise_pos, dt)] * 2
            + [pn(p.proc_noise_acc_z, p.proc_noise_vel, p.proc_noise_pos, dt)]
            + [(p.proc_noise_acc_xy * dt + p.proc_noise_vel) ** 2] * 2
            + [(p.proc_noise_acc_z * dt + p.proc_noise_vel) ** 2]
            + [(p.meas_noise_gyro_rollpitch * dt + p.proc_noise_att) ** 2] * 2
            + [(p.meas_noise_gyro_yaw * dt + p.proc_noise_att) ** 2], f)

    @property
    def position(self) -> np.ndarray:
        return self.S[X:Z + 1].copy()

    def _bound(self) -> None:
        """Symmetric, bounded covariance, as the firmware enforces after every step."""
        P = self.P
        P += P.T.copy()  # what numpy does for the overlap, without its search for one
        P *= self.dtype(0.5)
        if not P.max() <= MAX_COVARIANCE:  # also catches NaN
            P[np.isnan(P) | (P > MAX_COVARIANCE)] = MAX_COVARIANCE
        diag = P.diagonal()
        if diag.min() < MIN_COVARIANCE:
            np.fill_diagonal(P, np.maximum(diag, self.dtype(MIN_COVARIANCE)))

    def add_process_noise(self, ticks_ms: int) -> None:
        """Process noise of ``ticks_ms`` 1 ms loop ticks (each adds the same small amounts)."""
        if ticks_ms > 0:
            d = _DIAGONAL
            self.P[d] += self._noise_per_ms * self.dtype(ticks_ms)
            if self.P[d].max() > MAX_COVARIANCE:  # only the diagonal grew: bound only if needed
                self._bound()

    def predict(self, acc_mps2, gyro_rad_s, dt_s: float, flying: bool) -> None:
        f = self.dtype
        acc = np.asarray(acc_mps2, f)
        gx, gy, gz = np.asarray(gyro_rad_s, f)
        dt = f(dt_s)
        R, S = self.R, self.S
        A = np.eye(9, dtype=f)
        A[0:3, 3:6] = R * dt
        px, py, pz = S[PX], S[PY], S[PZ]
        A[0:3, D0] = (py * R[:, 2] - pz * R[:, 1]) * dt
        A[0:3, D1] = (-px * R[:, 2] + pz * R[:, 0]) * dt
        A[0:3, D2] = (px * R[:, 1] - py * R[:, 0]) * dt
        A[PY, PX], A[PZ, PX] = -gz * dt, gy * dt
        A[PX, PY], A[PZ, PY] = gz * dt, -gx * dt
        A[PX, PZ], A[PY, PZ] = -gy * dt, gx * dt
        g = f(GRAVITY)
        A[PY, D0], A[PZ, D0] = -g * R[2, 2] * dt, g * R[2, 1] * dt
        A[PX, D1], A[PZ, D1] = g * R[2, 2] * dt, -g * R[2, 0] * dt
        A[PX, D2], A[PY, D2] = -g * R[2, 1] * dt, g * R[2, 0] * dt
        d0, d1, d2 = gx * dt / 2, gy * dt / 2, gz * dt / 2
        A[6:9, 6:9] = _attitude_rotation(d0, d1, d2, f)
        self.P = (A @ self.P @ A.T).astype(f)
        dt2 = dt * dt
        body_acc = np.array([0, 0, acc[2]], f) if flying else acc
        dp = np.array([px, py, pz], f) * dt + body_acc * dt2 / 2
        self.S[0:3] += R @ dp
        self.S[Z] -= g * dt2 / 2
        v = np.array([px, py, pz], f)
        self.S[3:6] = v + dt * (body_acc + np.array([gz * py - gy * pz, -gz * px + gx * pz,
                                                     gy * px - gx * py], f) - g * R[2, :])
        dtw = np.array([gx, gy, gz], f) * dt
        angle = np.sqrt(dtw @ dtw) + f(EPS)
        ca, sa = _cos(angle / 2, f), _sin(angle / 2, f)
        q = _quat_mul(np.array([ca, *(sa * dtw / angle)], f), self.q)
        if not flying:
            keep = f(1 - self.params.attitude_reversion)
            q = keep * q + f(self.params.attitude_reversion) * self.q0
        self.q = (q / (np.sqrt(q @ q) + f(EPS))).astype(f)
        self.updated = True

    def scalar_update(self, h: np.ndarray, error: float, std: float) -> None:
        """A scalar measurement update.

        The firmware writes the covariance update in Joseph form,
        ``(KH - I) P (KH - I)' + K R K'``; with the optimal gain that equals
        ``P - (PH')(PH')' / (HPH' + R)``, computed here without two 9x9 products.
        """
        f = self.dtype
        ph = self.P @ h
        hphr = f(std) * f(std) + h @ ph
        gain = ph / hphr
        self.S += gain * f(error)
        self.P -= ph[:, None] * gain[None, :]  # np.outer's product, without its wrapper
        self._bound()
        self.updated = True

    def finalize(self) -> bool:
        """Move the attitude error into the reference quaternion, rotating the covariance along;
        whether there was an update to finalize."""
        if not self.updated:
            return False
        f = self.dtype
        v = self.S[D0:D2 + 1].copy()
        size = np.abs(v)
        if (size > 0.1e-3).any() and (size < 10).all():
            angle = np.sqrt(v @ v) + f(EPS)
            ca, sa = _cos(angle / 2, f), _sin(angle / 2, f)
            q = _quat_mul(np.array([ca, *(sa * v / angle)], f), self.q)
            self.q = (q / (np.sqrt(q @ q) + f(EPS))).astype(f)
            A = np.eye(9, dtype=f)
            A[6:9, 6:9] = _attitude_rotation(v[0] / 2, v[1] / 2, v[2] / 2, f)
            self.P = (A @ self.P @ A.T).astype(f)
        self.R = _rotation(self.q, f)
        self.S[D0:D2 + 1] = 0
        self._bound()
        self.updated = False
        return True

    def within_bounds(self) -> bool:
        """``kalmanSupervisorIsStateWithinBounds``: position and velocity inside the
        supervisor's limits. Each is compared as C compares, so a NaN state passes."""
        state = self.S[X:PZ + 1]  # position, then velocity
        return not ((state > _STATE_LIMITS) | (state < -_STATE_LIMITS)).any()

    def finalize_supervised(self) -> bool:
        """The end of one pass of the Kalman task: finalize, and reset the filter if the
        supervisor finds the state out of bounds (``estimator_kalman.c`` resets at the start of
        the next pass, before anything else uses the state); whether it reset."""
        if self.finalize() and not self.within_bounds():
            self.reset()
            return True
        return False

    def update_sweep(self, sensor_body, origin, rotor_rotation, predict_model, tilt, measured: float,
                     std: float, gate: OutlierFilter, now_ms: float) -> bool:
        """One sweep angle: predicted through ``predict_model(x, y, z)`` in the rotor frame.

        The geometry of one point is done in Python floats (numpy's per-call
        cost dominates at this size); the update itself in the filter's dtype.
        """
        (R00, R01, R02), (R10, R11, R12), (R20, R21, R22) = self.R.tolist()
        sx, sy, sz = sensor_body
        ox, oy, oz = origin
        x0, y0, z0 = self.S[:3].tolist()
        px = x0 + R00 * sx + R01 * sy + R02 * sz - ox
        py = y0 + R10 * sx + R11 * sy + R12 * sz - oy
        pz = z0 + R20 * sx + R21 * sy + R22 * sz - oz
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotor_rotation
        x = r00 * px + r10 * py + r20 * pz  # R_rotor^T (p - origin)
        y = r01 * px + r11 * py + r21 * pz
        z = r02 * px + r12 * py + r22 * pz
        r2 = x * x + y * y
        error = float(self.dtype(measured) - self.dtype(predict_model(x, y, z)))
        if not gate.validate(math.sqrt(r2), error, now_ms):
            return False
        tan_t = math.tan(tilt)
        z_tan_t = z * tan_t
        q_den = r2 - z_tan_t * z_tan_t
        if q_den <= 1e-4:
            return False
        qq = tan_t / math.sqrt(q_den)
        gx, gy, gz = (-y - x * z * qq) / r2, (x - y * z * qq) / r2, qq
        h = np.array([r00 * gx + r01 * gy + r02 * gz,  # R_rotor g, then nothing of the rest
                      r10 * gx + r11 * gy + r12 * gz,
                      r20 * gx + r21 * gy + r22 * gz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], self.dtype)
        self.scalar_update(h, error, std)
        return True

    def update_position(self, position, std: float) -> None:
        """``kalmanCoreUpdateWithPosition`` (mm_position.c): x, y and z, one scalar update each."""
        for i in range(3):
            h = np.zeros(9, self.dtype)
            h[X + i] = 1
            self.scalar_update(h, float(self.dtype(position[i]) - self.S[X + i]), std)

    def update_yaw_error(self, yaw_error: float, std: float) -> None:
        h = np.zeros(9, self.dtype)
        h[D2] = 1
        self.scalar_update(h, float(self.S[D2] - yaw_error), std)


def pass_start(ekf: Ekf, now_ms: int, noise_until_ms: int,
               prediction: tuple | None = None) -> int:
    """The start of the Kalman task's pass at ``now_ms`` (estimator_kalman.c's ``kalmanTask``,
    one pass a millisecond): the process noise of the passes after ``noise_until_ms`` that did
    nothing else, then a due prediction ``(acc, gyro, dt_s, flying)`` (``kalmanCorePredict``),
    then this pass's own process noise (``kalmanCoreAddProcessNoise``); the pass's queued
    measurements and its finalize follow. Returns the millisecond the noise is added up to."""
    if prediction is None:
        ekf.add_process_noise(now_ms - noise_until_ms)
    else:
        ekf.add_process_noise(now_ms - 1 - noise_until_ms)
        ekf.predict(*prediction)
        ekf.add_process_noise(1)
    return now_ms


def _sin(x, f):
    # scalars here: the table sine in Python floats is far cheaper than through numpy
    return f(arm_sin_scalar(float(x))) if f == np.float32 else np.sin(x)


def _cos(x, f):
    return f(arm_sin_scalar(float(x), cos=True)) if f == np.float32 else np.cos(x)


def _attitude_rotation(d0, d1, d2, f) -> np.ndarray:
    """Second-order rotation of the attitude-error covariance (Mueller, Hehn, D'Andrea)."""
    return np.array([[1 - d1 * d1 / 2 - d2 * d2 / 2, d2 + d0 * d1 / 2, -d1 + d0 * d2 / 2],
                     [-d2 + d0 * d1 / 2, 1 - d0 * d0 / 2 - d2 * d2 / 2, d0 + d1 * d2 / 2],
                     [d1 + d0 * d2 / 2, -d0 + d1 * d2 / 2, 1 - d0 * d0 / 2 - d1 * d1 / 2]], f)


def _quat_mul(dq: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.array([dq[0] * q[0] - dq[1] * q[1] - dq[2] * q[2] - dq[3] * q[3],
                     dq[1] * q[0] + dq[0] * q[1] + dq[3] * q[2] - dq[2] * q[3],
                     dq[2] * q[0] - dq[3] * q[1] + dq[0] * q[2] + dq[1] * q[3],
                     dq[3] * q[0] + dq[2] * q[1] - dq[1] * q[2] + dq[0] * q[3]], q.dtype)


def _rotation(q: np.ndarray, f) -> np.ndarray:
    w, x, y, z = q
    return np.array([[w * w + x * x - y * y - z * z, 2 * x * y - 2 * w * z, 2 * x * z + 2 * w * y],
                     [2 * x * y + 2 * w * z, w * w - x * x + y * y - z * z, 2 * y * z - 2 * w * x],
                     [2 * x * z - 2 * w * y, 2 * y * z + 2 * w * x, w * w - x * x - y * y + z * z]], f)


def ekf_models(system: LighthouseSystem):
    """Per station and sweep: rotor origin, rotation, calibration model of one point, plane tilt.

    The filter updates one sweep at a time, so all of it is in Python floats.
    """
    out = {}
    for sid in system.stations:
        for sw in (0, 1):
            tilt = float(plane_tilt(system.system_type, sw, np.float64))
            rot = tuple(tuple(float(v) for v in row) for row in rotor_rotation(system, sid, sw))
            model = scalar_model(system.system_type, system.calibrations[sid, sw], tilt)
            out[sid, sw] = (tuple(float(v) for v in system.origins[sid]), rot, model, tilt)
    return out
