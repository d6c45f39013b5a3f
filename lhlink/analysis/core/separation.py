"""A swarm's separations: how close its Crazyflies came, and how close their estimates said.

One motion-capture system tracks every body on one clock, so the true
distance between two Crazyflies is their tracks' distance at the same
camera time. Each one's estimates, once aligned with its own track
(:mod:`.alignment`: offsets onto the camera clock, transform into its frame),
give the distance the Crazyflies themselves believed. Both are compared on
a common grid where both tracks (and both estimates) exist. An estimated
separation below the true one is the risk a swarm planner runs: drones that
think they are apart while they are closer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.mocap import Mocap

from .alignment import Alignment

GRID_HZ = 100.0
MAX_GAP_S = 0.1  # a sample further than this from a measurement is not interpolated


@dataclass
class Separation:
    a: str
    b: str
    samples: int
    true_min_m: float
    true_min_at_s: float  # camera clock
    estimated_min_m: float
    estimated_min_at_s: float
    worst_underestimate_m: float  # largest (true - estimated) separation; > 0: closer than said
    worst_at_s: float


def _resample(t: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``values`` at ``grid`` by linear interpolation, NaN where no measurement is near."""
    ok = ~np.isnan(values).any(axis=1)
    t, values = t[ok], values[ok]
    out = np.full((len(grid), 3), np.nan)
    if len(t) < 2:
        return out
    for axis in range(3):
        out[:, axis] = np.interp(grid, t, values[:, axis])
    k = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
    gap = np.minimum(np.abs(grid - t[k - 1]), np.abs(t[k] - grid))
    out[(gap > MAX_GAP_S) | (grid < t[0]) | (grid > t[-1])] = np.nan
    return out


def track(mocap: Mocap) -> tuple[np.ndarray, np.ndarray]:
    """A mocap recording as (camera time in s, centroid)."""
    return mocap.t_ms / 1000, mocap.position


def estimated_track(mocap: Mocap, alignment: Alignment) -> tuple[np.ndarray, np.ndarray]:
    """A member's valid aligned estimates as (camera time in s, position in the camera frame)."""
    t = mocap.t_ms[0] / 1000 + alignment.t_s  # alignment times count from the track's start
    return t[alignment.valid], alignment.estimate[alignment.valid]


Track = tuple[np.ndarray, np.ndarray]  # (time s, positions) on the camera clock


def separation(a: str, b: str, truth_a: Track, truth_b: Track, estimate_a: Track,
               estimate_b: Track) -> Separation | None:
    """The pair's true and estimated separation over the time both are tracked and estimated;
    each argument is a (time s, positions) pair on the camera clock. None if they never overlap."""
    start = max(truth_a[0][0], truth_b[0][0], estimate_a[0][0], estimate_b[0][0])
    end = min(truth_a[0][-1], truth_b[0][-1], estimate_a[0][-1], estimate_b[0][-1])
    if not end > start:
        return None
    grid = np.arange(start, end, 1 / GRID_HZ)
    true = np.linalg.norm(_resample(*truth_a, grid) - _resample(*truth_b, grid), axis=1)
    est = np.linalg.norm(_resample(*estimate_a, grid) - _resample(*estimate_b, grid), axis=1)
    ok = ~np.isnan(true) & ~np.isnan(est)
    if not ok.any():
        return None
    grid, true, est = grid[ok], true[ok], est[ok]
    under = true - est
    i, j, k = int(np.argmin(true)), int(np.argmin(est)), int(np.argmax(under))
    return Separation(a, b, int(ok.sum()), float(true[i]), float(grid[i]), float(est[j]),
                      float(grid[j]), float(under[k]), float(grid[k]))
