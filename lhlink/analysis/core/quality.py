"""How well a per-estimate figure predicts a large aligned error: ROC AUC, and what rejecting
the worst tenth by it leaves."""
from __future__ import annotations

import numpy as np

LARGE_ERROR_M = 0.05
REJECT_SHARE = 0.10


def auc(score: np.ndarray, large: np.ndarray) -> float | None:
    """ROC AUC of ``score`` for the ``large`` errors (Mann-Whitney); None without both kinds."""
    n_large = int(large.sum())
    n_small = len(large) - n_large
    if not n_large or not n_small:
        return None
    ranks = average_ranks(score)
    return float((ranks[large].sum() - n_large * (n_large + 1) / 2) / (n_large * n_small))


def average_ranks(values: np.ndarray) -> np.ndarray:
    """1-based ranks, ties sharing their mean rank, all NaN if a value is (scipy's ``rankdata``,
    whose module alone takes longer to import than an analysis of a moving log)."""
    values = np.asarray(values, np.float64)
    if np.isnan(values).any():
        return np.full(len(values), np.nan)
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    first = np.flatnonzero(np.concatenate([[True], ordered[1:] != ordered[:-1]]))
    counts = np.diff(np.append(first, len(values)))
    ranks = np.empty(len(values))
    ranks[order] = np.repeat(first + (counts + 1) / 2, counts)
    return ranks


def share_after_rejecting(score: np.ndarray, large: np.ndarray) -> float:
    """The share of large errors among the estimates left once the worst tenth is dropped."""
    keep = score <= np.quantile(score, 1 - REJECT_SHARE)
    return float(large[keep].mean()) if keep.any() else float("nan")


def report(score: np.ndarray, delta: np.ndarray, error_m: np.ndarray) -> dict:
    """``files[LOG].quality`` of ``lhlink analyze --json``, for the aligned valid estimates."""
    large = error_m > LARGE_ERROR_M
    return {"auc_delta": auc(delta, large), "auc_score": auc(score, large),
            "share_over_5cm": {"all": float(large.mean()) if len(large) else None,
                               "reject10_delta": share_after_rejecting(delta, large),
                               "reject10_score": share_after_rejecting(score, large)}}
