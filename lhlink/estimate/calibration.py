"""Base-station calibration: the ideal -> distorted angle models and their inversion.

A rotor's light plane deviates from the ideal by its factory calibration
(phase, tilt, curve, gib). The firmware corrects a raw angle pair by
fixed-point iteration on the forward model; this module does the same, in the
same order of float32 operations, over whole arrays.
"""
from __future__ import annotations

import math

import numpy as np

from lhlink.protocol.lighthouse_mem import MAX_STATIONS, SWEEP_FIELDS, Calibration

from .arm_math import arm_cos_f32, arm_sin_f32, arm_sin_scalar
from .constants import (CALIBRATION_ITERATIONS, CALIBRATION_MAX_DELTA_RAD, LH1, LH2,
                        lh2_plane_tilt, tan30)

PHASE, TILT, CURVE, GIBMAG, GIBPHASE, OGEEMAG, OGEEPHASE = range(len(SWEEP_FIELDS))


def _sin(x, dtype):
    # the firmware's gib term uses CMSIS's table sine; float64 analysis uses the true one
    return arm_sin_f32(x) if dtype == np.float32 else np.sin(x)


def _cos(x, dtype):
    return arm_cos_f32(x) if dtype == np.float32 else np.cos(x)


def calibration_table(calibrations: dict[int, Calibration],
                      n_stations: int = MAX_STATIONS) -> np.ndarray:
    """Stations' sweep parameters as an array ``[station, sweep, field]`` (float64, exact f32 values)."""
    table = np.zeros((n_stations, 2, len(SWEEP_FIELDS)))
    for sid, cal in calibrations.items():
        table[sid] = [s.values() for s in cal.sweeps]
    return table


def model_lh1(x, y, z, sweep: np.ndarray, dtype=np.float32):
    """LH1 calibration measurement model: the distorted angle of point (x, y, z) in a rotor frame.

    ``sweep`` holds the sweep's calibration fields on its last axis.
    """
    c = np.asarray(sweep, dtype)
    ax = np.arctan2(y, x)
    ay = np.arctan2(z, x)
    r = np.sqrt(x * x + y * y)
    comp_tilt = np.arcsin(np.clip(z * np.tan(c[..., TILT]) / r, dtype(-1), dtype(1)))
    comp_gib = -c[..., GIBMAG] * _sin(ax + c[..., GIBPHASE], dtype)
    comp_curve = c[..., CURVE] * ay * ay
    return ax - (comp_tilt + c[..., PHASE] + comp_gib + comp_curve)


def model_lh2(x, y, z, tilt, sweep: np.ndarray, dtype=np.float32):
    """LH2 calibration measurement model for a plane of nominal tilt ``tilt`` (-t or +t)."""
    c = np.asarray(sweep, dtype)
    ax = np.arctan2(y, x)
    r = np.sqrt(x * x + y * y)
    base = ax + np.arcsin(np.clip(z * np.tan(tilt - c[..., TILT]) / r, dtype(-1), dtype(1)))
    comp_gib = -c[..., GIBMAG] * _cos(ax + c[..., GIBPHASE], dtype)
    return base - (c[..., PHASE] + comp_gib)


def scalar_model(system_type: int, sweep, tilt: float):
    """``model_lh1`` / ``model_lh2`` for one point in Python floats, as a function of (x, y, z).

    The EKF evaluates one sweep at a time, where numpy's per-call cost would
    dominate; the formulas (and CMSIS's table sine) are the same.
    """
    phase, ctilt, curve, gibmag, gibphase = (float(v) for v in list(sweep)[:5])
    if system_type == LH2:
        tan_t = math.tan(tilt - ctilt)

        def lh2(x, y, z):
            ax = math.atan2(y, x)
            r = math.sqrt(x * x + y * y)
            base = ax + math.asin(max(-1.0, min(1.0, z * tan_t / r)))
            return base - (phase - gibmag * arm_sin_scalar(ax + gibphase, cos=True))
        return lh2
    tan_tilt = math.tan(ctilt)

    def lh1(x, y, z):
        ax, ay = math.atan2(y, x), math.atan2(z, x)
        r = math.sqrt(x * x + y * y)
        comp_tilt = math.asin(max(-1.0, min(1.0, z * tan_tilt / r)))
        comp_gib = -gibmag * arm_sin_scalar(ax + gibphase)
        return ax - (comp_tilt + phase + comp_gib + curve * ay * ay)
    return lh1


def ideal_to_distorted(ideal: np.ndarray, calib: np.ndarray, system_type: int,
                       dtype=np.float32) -> np.ndarray:
    """Distorted angle pairs ``(..., 2)`` for ideal pairs; ``calib`` is ``(..., 2 sweeps, 7)``."""
    a0, a1 = ideal[..., 0], ideal[..., 1]
    one = dtype(1.0)
    if system_type == LH1:
        y, z = np.tan(a0), np.tan(a1)
        d0 = model_lh1(one, y, z, calib[..., 0, :], dtype)
        d1 = model_lh1(one, z, -y, calib[..., 1, :], dtype)
    elif system_type == LH2:
        t = dtype(lh2_plane_tilt(dtype))
        y = np.tan((a1 + a0) / dtype(2.0))
        z = np.sin(a1 - a0) / (dtype(tan30(dtype)) * (np.cos(a1) + np.cos(a0)))
        d0 = model_lh2(one, y, z, -t, calib[..., 0, :], dtype)
        d1 = model_lh2(one, y, z, t, calib[..., 1, :], dtype)
    else:
        raise ValueError(f"unknown Lighthouse system type {system_type}")
    return np.stack([d0, d1], axis=-1)


def correct(raw: np.ndarray, calib: np.ndarray, system_type: int, dtype=np.float32) -> np.ndarray:
    """Raw measured angle pairs ``(..., 2)`` -> calibrated (ideal) pairs, as the firmware iterates.

    Start at the raw pair; up to five times add ``raw - distorted(estimate)``,
    stopping (per sample) once both updates are below 0.0005 rad.
    """
    raw = np.asarray(raw, dtype)
    calib = np.asarray(calib, dtype)
    estimate = raw.copy()
    active = np.ones(raw.shape[:-1], bool)
    for _ in range(CALIBRATION_ITERATIONS):
        if not active.any():
            break
        idx = np.nonzero(active)
        delta = raw[idx] - ideal_to_distorted(estimate[idx], calib[idx], system_type, dtype)
        estimate[idx] = estimate[idx] + delta
        done = np.all(np.abs(delta.astype(np.float64)) < CALIBRATION_MAX_DELTA_RAD, axis=-1)
        active[tuple(i[done] for i in idx)] = False
    return estimate


def lh2_to_lh1(angles: np.ndarray, dtype=np.float32) -> np.ndarray:
    """LH2 plane angles ``(..., 2)`` -> the LH1-form pair (horizontal, vertical) rays are built from."""
    a0, a1 = np.asarray(angles[..., 0], dtype), np.asarray(angles[..., 1], dtype)
    h = (a0 + a1) / dtype(2.0)
    v = np.arctan2(np.sin(a1 - a0), dtype(tan30(dtype)) * (np.cos(a0) + np.cos(a1)))
    return np.stack([h, v], axis=-1)
