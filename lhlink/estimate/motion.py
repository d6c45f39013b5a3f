"""How the deck's motion between its sweeps displaces a crossing-beam estimate.

A crossing beam combines four sweeps (two per station) taken at different
times: an LH2 station's two sweeps a third of a rotor period apart, the two
stations' at a phase that drifts through a whole period every few seconds. A
deck moving at v is crossed by each sweep where it was then, so each sweep
angle is off by its gradient in position times v times the sweep's time from
a reference; the crossing beam turns those angle errors into a position error,
to first order their least-squares solution. The reference time is the mean
sweep age over the recording: a constant delay is the alignment's (the
estimates' timestamps against the truth), only its variation from estimate to
estimate is an error. The velocity is the estimates' own, from their
neighbours, so a shift is known one estimate late.

Used twice: as the quality score's motion term (:mod:`.quality`), and to
compensate the frame replay's estimates (``frames-compensated``).
"""
from __future__ import annotations

import numpy as np

from .constants import N_SENSORS, SENSOR_POSITIONS_M
from .measurement import predict
from .system import LighthouseSystem


def motion_shift(position: np.ndarray, t_s: np.ndarray, sweep_s: np.ndarray,
                 system: LighthouseSystem, pair) -> np.ndarray:
    """Per estimate ``(n, 3)``, m in the Lighthouse frame: where the motion between its sweeps
    put it, less where the deck was at the reference time; ``sweep_s`` ``(n, 2 stations, 2
    sweeps)`` is each sweep's time in s from the estimate's (NaN: unknown, a NaN shift)."""
    position = np.asarray(position, np.float64)
    n = len(position)
    if n < 2:
        return np.zeros((n, 3))
    velocity = np.gradient(position, t_s, axis=0)
    per_sweep = np.zeros((n, N_SENSORS, 2, 2, 3))
    for k, station in enumerate(pair):
        for sweep in (0, 1):
            per_sweep[:, :, k, sweep] = predict(position[:, None, :], SENSOR_POSITIONS_M[None], system,
                                          station, sweep, dtype=np.float64)[1]
    jac = per_sweep.reshape(n, -1, 3)
    times = sweep_s.reshape(n, -1)
    known = np.isfinite(times).all(axis=1)
    mean_age = -float(times[known].mean()) if known.any() else 0.0
    since_reference = np.broadcast_to(sweep_s[:, None], (n, N_SENSORS, 2, 2)).reshape(n, -1) + mean_age
    angle_change = since_reference * np.einsum("nrc,nc->nr", jac, velocity)
    normal = np.einsum("nrc,nrd->ncd", jac, jac)
    ok = np.isfinite(angle_change).all(axis=1) & (np.linalg.det(normal) > 0)
    out = np.full((n, 3), np.nan)
    rhs = np.einsum("nrc,nr->nc", jac[ok], angle_change[ok])
    out[ok] = np.linalg.solve(normal[ok], rhs[..., None])[..., 0]
    return out
