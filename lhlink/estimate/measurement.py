"""The sweep-angle measurement model (paper eq. 4-9): what a sensor should see, and how that changes.

For a Crazyflie at ``position`` with attitude ``R_cf``, sensor ``s`` sits at
``p = position + R_cf s``; in a rotor's frame it is ``q = R_rotor^T (p - origin)``.
The predicted angle is the calibration model at ``q``; the Jacobian row is the
firmware's: eq. (7)-(8) of the ideal plane in the rotor frame (nominal tilt,
calibration ignored), rotated back to the world by ``R_rotor``, and skipped
where ``r^2 - (z tan t)^2 <= 1e-4``. The EKF and the mock both call this.
"""
from __future__ import annotations

import numpy as np

from .calibration import model_lh1, model_lh2
from .constants import LH1, LH1_ROTOR2_ROTATION, LH2, lh2_plane_tilt
from .system import LighthouseSystem

JACOBIAN_SINGULARITY = 1e-4


def rotor_rotation(system: LighthouseSystem, station: int, sweep: int) -> np.ndarray:
    """Rotor frame -> world: LH1's second rotor is the station's turned by LH1_ROTOR2_ROTATION."""
    r = system.rotations[station]
    if system.system_type == LH1 and sweep == 1:
        return (r.astype(np.float32) @ LH1_ROTOR2_ROTATION).astype(np.float32)
    return r


def plane_tilt(system_type: int, sweep: int, dtype=np.float32):
    """Nominal light-plane tilt: 0 for LH1, -pi/6 / +pi/6 for LH2's sweeps 0 / 1."""
    if system_type == LH1:
        return dtype(0.0)
    t = dtype(lh2_plane_tilt(dtype))
    return -t if sweep == 0 else t


def predict(position, sensor_body, system: LighthouseSystem, station: int, sweep: int,
            attitude=None, dtype=np.float32):
    """Predicted sweep angle, its Jacobian w.r.t. position, and where the Jacobian exists.

    ``position`` is ``(..., 3)`` in the Lighthouse frame, ``sensor_body`` the
    sensor's offset in the body frame ``(..., 3)``, ``attitude`` the body ->
    world rotation ``(..., 3, 3)`` (identity if None). Returns ``(angle (...),
    jacobian (..., 3), ok (...))``; the Jacobian is zero where not ok.
    """
    angle, (x, y, z), rot, t = _angle(position, sensor_body, system, station, sweep, attitude,
                                      dtype)
    tan_t = np.tan(t)
    r2 = x * x + y * y
    z_tan_t = z * tan_t
    q_num = r2 - z_tan_t * z_tan_t
    ok = q_num > dtype(JACOBIAN_SINGULARITY)
    qq = tan_t / np.sqrt(np.where(ok, q_num, dtype(1)))
    g_rotor = np.stack([(-y - x * z * qq) / r2, (x - y * z * qq) / r2, np.broadcast_to(qq, x.shape)],
                       axis=-1)
    jac = g_rotor @ rot.T  # = R_rotor g
    return angle, np.where(ok[..., None], jac, dtype(0)), ok


def angle(position, sensor_body, system: LighthouseSystem, station: int, sweep: int,
          attitude=None, dtype=np.float32):
    """:func:`predict`'s angle alone (the same numbers): what a sensor sees, without the
    Jacobian a simulated deck does not need."""
    return _angle(position, sensor_body, system, station, sweep, attitude, dtype)[0]


def _angle(position, sensor_body, system: LighthouseSystem, station: int, sweep: int, attitude,
           dtype):
    """The predicted angle, the point in the rotor frame, the rotor's rotation, the plane tilt."""
    pos = np.asarray(position, dtype)
    s = np.asarray(sensor_body, dtype)
    if attitude is not None:
        s = np.einsum("...ij,...j->...i", np.asarray(attitude, dtype), s)
    p = pos + s
    rot = np.asarray(rotor_rotation(system, station, sweep), dtype)
    d = p - np.asarray(system.origins[station], dtype)
    q = d @ rot  # = R_rotor^T d for row vectors
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    calib = system.calibrations[station, sweep]
    t = plane_tilt(system.system_type, sweep, dtype)
    if system.system_type == LH2:
        angle = model_lh2(x, y, z, t, calib, dtype)
    else:
        angle = model_lh1(x, y, z, calib, dtype)
    return angle, (x, y, z), rot, t


def ideal_angles(point_rotor, system_type: int, sweep: int):
    """The ideal (uncalibrated) angle of a point in a rotor frame: eq. (4)."""
    x, y, z = (np.asarray(point_rotor, np.float64)[..., i] for i in range(3))
    t = float(plane_tilt(system_type, sweep, np.float64))
    return np.arctan2(y, x) + np.arcsin(z * np.tan(t) / np.hypot(x, y))
