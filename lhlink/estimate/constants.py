"""Firmware constants of the Lighthouse deck and pipeline, defined once."""
import numpy as np

SENSOR_POSITIONS_M = np.array([
    [-0.015, +0.0075, 0.0],
    [-0.015, -0.0075, 0.0],
    [+0.015, +0.0075, 0.0],
    [+0.015, -0.0075, 0.0],
], dtype=np.float32)
"""Deck sensor positions in the Crazyflie body frame (SENSOR_POS_L = 0.030/2, _W = 0.015/2)."""

N_SENSORS = 4
N_SWEEPS = 2

LH1, LH2 = 1, 2

GRAVITY = 9.81
"""m/s^2, the firmware's GRAVITY_MAGNITUDE: the accelerometer's 1 g, the EKF's model."""


def lh2_plane_tilt(dtype=np.float32):
    """The LH2 light planes are tilted -t (sweep 0) and +t (sweep 1): t = M_PI_F / 6 onboard."""
    return np.float32(np.float32(np.pi) / np.float32(6.0)) if dtype == np.float32 else np.pi / 6


def tan30(dtype=np.float32):
    """tan(pi/6): onboard a float32 literal (not tanf(t)); exact in float64 analysis."""
    return np.float32(0.5773502691896258) if dtype == np.float32 else np.tan(np.pi / 6)

CALIBRATION_ITERATIONS = 5
CALIBRATION_MAX_DELTA_RAD = 0.0005
"""Correction stops once both angle updates are below this (compared in double)."""

RAY_DEGENERACY = np.float32(1e-5)
"""Two rays are too close to parallel when |a*c - b*b| < this."""

LH1_ROTOR2_ROTATION = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float32)
"""LH1's second rotor frame relative to the base station: R_rotor = R_bs @ this."""


LH2_MAX_RATE_HZ = 50
"""lighthouse.lh2maxRate default: LH2 samples are thinned to at most this."""
