"""Spatiotemporal alignment of Crazyflie estimates with motion capture (paper IV-A, IV-B).

For a start/end offset pair (ms, added to the Crazyflie's LED on/off times):

1. rescale the Crazyflie clock onto the mocap clock (eq. 12);
2. interpolate mocap at the rescaled estimate times (eq. 13; NaN stays NaN);
3. keep the valid points (IV-B) and fit the rigid transform LH -> mocap
   (Arun et al., eq. 14); the figure of merit is the mean error (eq. 16).

The offsets absorb the mocap's unknown latency. Every step is vectorised over
a batch of offset pairs, so a search evaluates hundreds of them in a few numpy
calls, and the search itself refines coarse to fine instead of trying every
1 ms pair.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from lhlink.protocol.mocap import Mocap

from lhlink.protocol.usdlog import UsdLog

from ...errors import AnalysisInputError
from ...estimate.series import CROSSING_BEAM, EKF, EstimateSeries
from .metrics import Accuracy, accuracy, is_stationary

DELTA_MAX_M = 0.1
"""Crossing beam: a point is valid only while the rays' delta is below this."""
EKF_GAP_S = 0.25
EKF_GAP_HOLD_S = 1.0
"""EKF: invalid from the start of a >0.25 s gap in lhAngle events until 1 s after it ends."""
OFFSET_RANGE_MS = (-100.0, 100.0)
PUBLISHED_GRID_MS = np.arange(-100, 100, 5)
"""The published method's offsets: every pair of -100, -95, ..., 95 ms."""
_BATCH_POINTS = 100_000  # offsets x points evaluated per numpy batch


class AlignmentInput:
    """One log's estimates and its mocap track, with everything that does not depend on the offsets.

    ``series`` is kept as given; ``window`` is the part of it that some offset
    pair can put inside the LED window, which is all the search evaluates.
    """

    def __init__(self, series: EstimateSeries, mocap: Mocap, start_ms: float, end_ms: float):
        self.series, self.mocap = series, mocap
        self.start_ms, self.end_ms = start_ms, end_ms  # LEDs on and off, Crazyflie clock
        lo, hi = OFFSET_RANGE_MS
        t = series.t_ms
        first = max(int(np.searchsorted(t, start_ms + lo)) - 1, 0)
        last = int(np.searchsorted(t, end_ms + hi, side="right")) + 1
        self.first = first  # the window's first estimate, in the series
        self.window = EstimateSeries(series.kind, t[first:last], series.position[first:last],
                                     None if series.delta is None else series.delta[first:last],
                                     series.angle_t_ms)
        self.mocap_t_s = (mocap.t_ms - mocap.t_ms[0]) / 1000
        self.stationary = is_stationary(mocap.position)
        self.mocap_duration_ms = self.mocap_t_s[-1] * 1000
        self.always_invalid = np.zeros(len(self.window), bool)
        if self.window.kind == CROSSING_BEAM and self.window.delta is not None:
            self.always_invalid |= ~(self.window.delta < DELTA_MAX_M)
        tm = self.mocap_t_s
        self.knot_dt = np.diff(tm)
        knot_slope = np.diff(mocap.position, axis=0)
        # lookup table: for a time bin, the first knot index j with tm[j] > bin start
        self.lut_per_s = min(2.0 / self.knot_dt.min(), 20_000.0)
        bins = np.arange(int((tm[-1] - tm[0]) * self.lut_per_s) + 2) / self.lut_per_s + tm[0]
        self.knot_lut = np.clip(np.searchsorted(tm, bins, side="right"), 1, len(tm) - 1)
        # a bin holds at most this many knots, so as many comparisons find the right one
        self.lut_corrections = int(np.diff(self.knot_lut).max(initial=0))
        self.knot_t = np.append(tm, np.inf)
        self.mocap_axes = [np.ascontiguousarray(mocap.position[:, i]) for i in range(3)]
        self.slope_axes = [np.ascontiguousarray(knot_slope[:, i]) for i in range(3)]
        gaps = np.diff(series.angle_t_ms) if series.kind == EKF else np.zeros(0)
        # gaps that could exceed 0.25 s in rescaled time for any plausible clock scale
        self.gap_at = np.flatnonzero(gaps > EKF_GAP_S * 1000 * 0.9)

    def thinned(self, stride: int) -> "AlignmentInput":
        """Every ``stride``-th estimate, sharing the mocap tables: a cheap map of the error surface."""
        view = copy.copy(self)
        w = self.window
        view.window = EstimateSeries(w.kind, w.t_ms[::stride], w.position[::stride],
                                     None if w.delta is None else w.delta[::stride], w.angle_t_ms)
        view.always_invalid = self.always_invalid[::stride]
        return view


@dataclass
class Alignment:
    offsets_ms: tuple[float, float]
    rotation: np.ndarray  # (3, 3) LH frame -> mocap frame
    translation: np.ndarray  # (3,)
    t_s: np.ndarray  # rescaled estimate times on the mocap clock, window only
    estimate: np.ndarray  # (n, 3) aligned estimates, mocap frame
    truth: np.ndarray  # (n, 3) interpolated mocap
    valid: np.ndarray  # (n,)
    error_m: np.ndarray  # (n_valid,) Euclidean error of the valid points
    index: np.ndarray | None = None  # (n,) each point's estimate in the aligned series

    @property
    def mean_error_m(self) -> float:
        return float(self.error_m.mean())

    @property
    def accuracy(self) -> Accuracy:
        """Eq. (16) statistics of the valid points: mean, RMS, median, 95th percentile, max."""
        return accuracy(self.error_m)


def sync_events(log: UsdLog) -> tuple[float, float]:
    """Crazyflie times (ms) the active-marker LEDs went on and off: the clock-sync events.

    On is the first change to a lit mode (1 in the dataset's firmware; the
    current one's markers modes are 1-3), off the first change to 0 after it.
    """
    if "activeMarkerModeChanged" not in log:
        raise AnalysisInputError("the log has no activeMarkerModeChanged events (LED sync)")
    amm = log["activeMarkerModeChanged"]
    mode, t = np.asarray(amm["mode"]), amm.timestamp_ms
    on = np.flatnonzero(mode != 0)
    if not len(on):
        raise AnalysisInputError("the log never switched the active-marker LEDs on")
    off = np.flatnonzero((mode == 0) & (np.arange(len(mode)) > on[0]))
    if not len(off):
        raise AnalysisInputError("the log never switched the active-marker LEDs off after on")
    return float(t[on[0]]), float(t[off[0]])


def _window(problem: AlignmentInput, offsets: np.ndarray):
    """Per offset pair: time scale, rescaled times, and the estimates inside the LED window."""
    t = problem.window.t_ms
    start = problem.start_ms + offsets[:, 0]
    end = problem.end_ms + offsets[:, 1]
    scale = problem.mocap_duration_ms / (end - start)
    first = np.searchsorted(t, start, side="left")
    last = np.searchsorted(t, end, side="left")
    # the published method slices [first:last], and [first:-1] when no estimate reaches the end
    last = np.where(last >= len(t), len(t) - 1, last)
    first = np.where(first >= len(t), 0, first)
    idx = np.arange(len(t))
    inside = (idx >= first[:, None]) & (idx < last[:, None])
    t_s = (t[None, :] - start[:, None]) / 1000 * scale[:, None]
    return scale, start, t_s, inside


def _interp(problem: AlignmentInput, t_s: np.ndarray) -> np.ndarray:
    """Mocap positions interpolated at ``t_s`` ``(k, n)``, as ``(3, k, n)``, clamped like np.interp.

    The knot index comes from a uniform lookup table finer than the mocap
    frame spacing, corrected by comparison, instead of a binary search; the
    coordinates are gathered from separate 1-D arrays, which numpy does fastest.
    """
    tm = problem.mocap_t_s
    q = np.clip(t_s, tm[0], tm[-1])
    j = problem.knot_lut[((q - tm[0]) * problem.lut_per_s).astype(np.intp)]
    for _ in range(problem.lut_corrections):
        j += problem.knot_t[j] <= q
    j = np.minimum(j, len(tm) - 1) - 1
    w = (q - tm[j]) / problem.knot_dt[j]
    out = np.empty((3,) + q.shape)
    on_knot = w == 0  # there np.interp returns the sample itself, even beside a NaN
    for axis in range(3):
        low = problem.mocap_axes[axis][j]
        out[axis] = low + w * problem.slope_axes[axis][j]
        if on_knot.any():
            out[axis][on_knot] = low[on_knot]
    return out


def _valid(problem: AlignmentInput, scale, start, t_s, inside, truth) -> np.ndarray:
    valid = inside & ~np.isnan(truth[0]) & ~problem.always_invalid
    if len(problem.gap_at):
        ta = problem.window.angle_t_ms
        begin = (ta[problem.gap_at][None, :] - start[:, None]) / 1000 * scale[:, None]
        finish = (ta[problem.gap_at + 1][None, :] - start[:, None]) / 1000 * scale[:, None]
        for g in range(len(problem.gap_at)):
            is_gap = (finish[:, g] - begin[:, g]) > EKF_GAP_S
            hidden = (t_s >= begin[:, g, None]) & (t_s <= finish[:, g, None] + EKF_GAP_HOLD_S)
            valid &= ~(is_gap[:, None] & hidden)
    return valid


def rigid_transform(a: np.ndarray, b: np.ndarray, weight: np.ndarray):
    """Least-squares rotation and translation with ``R a + t ~ b`` (Arun, Huang, Blostein 1987).

    Batched: ``a`` is ``(n, 3)`` (shared by every fit), ``b`` is ``(3, k, n)``
    (coordinate-major) and zero where the 0/1 ``weight`` ``(k, n)`` is zero;
    each fit uses its selected points. Returns ``R (k, 3, 3)``, ``t (k, 3)``; a
    reflection is corrected as in the published code.
    """
    w = weight.astype(np.float64)
    total = np.maximum(w.sum(axis=1), 1.0)  # a fit with no point: identity, judged by its count
    ca = (w @ a) / total[:, None]
    cb = b.sum(axis=2).T / total[:, None]
    # sum w (a - ca)(b - cb)^T = sum w a b^T - total ca cb^T; b is already zero off the weights
    h = np.stack([b[j] @ a for j in range(3)], axis=2) - total[:, None, None] * (
        ca[:, :, None] * cb[:, None, :])
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, 1, 2)))
    v[:, :, 2] *= d[:, None]
    r = v @ np.swapaxes(u, 1, 2)
    t = cb - np.einsum("kij,kj->ki", r, ca)
    return r, t


def _evaluate(problem: AlignmentInput, offsets: np.ndarray, keep: bool = False):
    scale, start, t_s, inside = _window(problem, offsets)
    truth = _interp(problem, t_s)
    valid = _valid(problem, scale, start, t_s, inside, truth)
    truth0 = truth.copy() if keep else truth
    np.copyto(truth0, 0.0, where=~valid)
    r, t = rigid_transform(problem.window.position, truth0, valid)
    # aligned estimates, coordinate-major: est[j, k, n] = sum_i R[k, j, i] a[n, i] + t[k, j]
    a = problem.window.position
    diff = np.stack([r[:, j, :] @ a.T + t[:, j, None] for j in range(3)]) - truth0
    err = np.sqrt(diff[0] ** 2 + diff[1] ** 2 + diff[2] ** 2)
    est = diff + truth0 if keep else None
    count = valid.sum(axis=1)
    mean = np.where(count > 3, (err * valid).sum(axis=1) / np.maximum(count, 1), np.inf)
    if keep:
        return mean, (r, t, t_s, est, truth, valid, inside, err)
    return mean, None


def mean_errors(problem: AlignmentInput, offsets) -> np.ndarray:
    """Mean aligned error (m) for each ``(start, end)`` offset pair in ms."""
    offsets = np.atleast_2d(np.asarray(offsets, np.float64))
    per_batch = max(1, _BATCH_POINTS // max(1, len(problem.window)))
    out = [_evaluate(problem, offsets[i:i + per_batch])[0]
           for i in range(0, len(offsets), per_batch)]
    return np.concatenate(out) if out else np.zeros(0)


def align(problem: AlignmentInput, offsets_ms: tuple[float, float]) -> Alignment:
    """The full alignment at one offset pair."""
    _, (r, t, t_s, est, truth, valid, inside, err) = _evaluate(
        problem, np.array([offsets_ms], np.float64), keep=True)
    keep = inside[0]
    return Alignment((float(offsets_ms[0]), float(offsets_ms[1])), r[0], t[0], t_s[0][keep],
                     est[:, 0].T[keep], truth[:, 0].T[keep], valid[0][keep], err[0][valid[0]],
                     problem.first + np.flatnonzero(keep))


def _grid(values_a, values_b) -> np.ndarray:
    a, b = np.meshgrid(values_a, values_b, indexing="ij")
    return np.column_stack([a.ravel(), b.ravel()])


def grid_search(problem: AlignmentInput, grid=PUBLISHED_GRID_MS) -> tuple[tuple[float, float], float]:
    """The published brute force: every pair of the grid. Returns (best offsets, mean error)."""
    pairs = _grid(grid, grid)
    errors = mean_errors(problem, pairs)
    best = int(np.argmin(errors))  # first minimum, as the published strict '<' keeps
    return (float(pairs[best, 0]), float(pairs[best, 1])), float(errors[best])


COARSE_STEP_MS = 20.0
COARSE_STRIDE = 4
"""The 20 ms map of the error surface uses every 4th estimate; every later stage uses all."""
FLAT_SURFACE = 0.2
"""When the median coarse error is within 20 % of the best and the track stands still, the
offsets are not identifiable from the coarse grid: every pair of the published grid is tried."""


def search_offsets(problem: AlignmentInput, resolution_ms: float = 0.25) -> tuple[tuple[float, float], float]:
    """Best offsets in the published window (±100 ms), coarse to fine.

    A 20 ms grid from -100 to +100 ms maps the error surface (on a quarter of
    the estimates), so every pair of the published 5 ms grid lies within 10 ms
    of a coarse point. Where the map has a clear basin (a moving track), the
    5 ms lattice within 10 ms of its three best points is evaluated: it holds
    the published grid's optimum whenever that optimum lies in the basin of
    one of them, which a smooth error surface ensures, but it is not a proof.
    Where the map is flat and the track stands still (the offsets are not
    identifiable) every pair of the published grid is evaluated. A moving track
    whose error hardly depends on the offsets (a flow deck's drift dominates it)
    keeps the basin's lattice: its surface is smooth too, and the whole grid
    would be most of the analysis's time. Then 1 ms and finer lattices
    around the best refine it up to the window's edges, without evaluating
    every 1 ms pair.
    """
    lo, hi = OFFSET_RANGE_MS
    coarse_axis = np.arange(lo, hi + COARSE_STEP_MS / 2, COARSE_STEP_MS)
    coarse = _grid(coarse_axis, coarse_axis)
    err = mean_errors(problem.thinned(COARSE_STRIDE), coarse)
    finite = err[np.isfinite(err)]
    lattice = PUBLISHED_GRID_MS
    if not len(finite) or (np.median(finite) - finite.min() < FLAT_SURFACE * finite.min()
                           and problem.stationary):
        near = _grid(lattice, lattice)
    else:
        seeds = coarse[np.argsort(err, kind="stable")[:3]]
        near = np.unique(np.concatenate([
            _grid(lattice[np.abs(lattice - a) <= 10], lattice[np.abs(lattice - b) <= 10])
            for a, b in seeds]), axis=0)
    err_near = mean_errors(problem, near)
    best, best_err = near[int(np.argmin(err_near))], float(err_near.min())
    for step, span in ((1.0, 3.0), (resolution_ms, 1.0 - resolution_ms)):
        if step < resolution_ms:
            break
        ticks = np.arange(-span, span + step / 2, step)
        cand = np.unique(_grid(np.clip(best[0] + ticks, lo, hi), np.clip(best[1] + ticks, lo, hi)),
                         axis=0)
        e = mean_errors(problem, cand)
        if e.min() < best_err:
            best, best_err = cand[int(np.argmin(e))], float(e.min())
    return (float(best[0]), float(best[1])), best_err
