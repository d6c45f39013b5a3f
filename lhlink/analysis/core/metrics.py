"""Sample frequency, precision (jitter, eq. 15) and accuracy (eq. 16) statistics."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Precision:
    freq_mean_hz: float
    freq_std_hz: float
    jitter_mm: float
    samples: int  # position differences pooled
    per_s: float = float("nan")  # estimates per second: count over each log's span, pooled

    def as_dict(self) -> dict:
        return asdict(self)


def precision(times_ms: list[np.ndarray], positions: list[np.ndarray]) -> Precision:
    """Frequency (mean, std of 1/dt) and RMS of consecutive position differences.

    Differences are taken within each file, then pooled; a difference that
    involves a NaN position (a mocap dropout) is skipped. ``per_s`` is another
    figure: how many estimates a second (count over span), which the paper's
    frequency (the mean of 1/dt, dominated by the short gaps) is not.
    """
    dt_s = np.concatenate([np.diff(t) / 1000 for t in times_ms]) if times_ms else np.zeros(0)
    dp = np.concatenate([np.diff(p, axis=0) for p in positions]) if positions else np.zeros((0, 3))
    ok = ~np.isnan(dp).any(axis=1)
    dt_s, dp = dt_s[ok], dp[ok]
    if not len(dp):
        return Precision(float("nan"), float("nan"), float("nan"), 0)
    span_s = sum((t[-1] - t[0]) / 1000 for t in times_ms if len(t) > 1)
    per_s = sum(len(t) for t in times_ms) / span_s if span_s > 0 else float("nan")
    freq = 1 / dt_s
    dist = np.linalg.norm(dp, axis=1)
    return Precision(float(freq.mean()), float(freq.std()), float(np.sqrt(np.mean(dist ** 2)) * 1000),
                     int(len(dist)), float(per_s))


@dataclass(frozen=True)
class Accuracy:
    n: int
    mean_m: float
    median_m: float
    p95_m: float
    max_m: float
    rms_m: float = float("nan")  # root mean square: what evo_ape reports as rmse

    def as_dict(self) -> dict:
        return asdict(self)


def accuracy(error_m: np.ndarray) -> Accuracy:
    e = np.asarray(error_m, np.float64)
    if not len(e):
        nan = float("nan")
        return Accuracy(0, nan, nan, nan, nan, nan)
    return Accuracy(int(len(e)), float(e.mean()), float(np.median(e)),
                    float(np.percentile(e, 95)), float(e.max()), float(np.sqrt(np.mean(e ** 2))))


STATIONARY_RANGE_M = 0.01
"""A track whose valid mocap positions stay within 1 cm on every axis is stationary."""


def is_stationary(mocap_positions: np.ndarray) -> bool:
    valid = mocap_positions[~np.isnan(mocap_positions).any(axis=1)]
    return bool(len(valid)) and bool(np.ptp(valid, axis=0).max() < STATIONARY_RANGE_M)
