"""How many estimates an estimator gives, in the two figures that are easily confused: the
paper's frequency (mean and std of 1/dt, dominated by the short gaps) and the estimates per
second (count over span)."""
from __future__ import annotations

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ...estimate.registry import ONBOARD
from ...estimate.series import EstimateSeries
from .metrics import precision


def frames_versus_onboard(result: EstimateSeries, log: UsdLog) -> dict:
    """Estimates from frames (:func:`lhlink.estimate.frames.replay_frames`) beside the onboard
    ones: counts, estimates per second (count over span) and the paper's frequency figure
    (mean and std of 1/dt), never confused."""
    def figures(t_ms, position):
        pr = precision([t_ms], [position])
        return {"count": int(len(t_ms)), "per_s": pr.per_s, "freq_mean_hz": pr.freq_mean_hz,
                "freq_std_hz": pr.freq_std_hz, "jitter_mm": pr.jitter_mm}

    counts = result.frames
    assert counts is not None, "a replay from frames carries its frame counts"
    report = {"processor": counts.processor.name, "frames": counts.frames,
              "groups": counts.groups, "groups_used": counts.groups_used,
              "angle_sets": {str(ch): n for ch, n in sorted(counts.sweep_pairs.items())},
              "from_frames": figures(result.t_ms, np.asarray(result.position, np.float64))}
    if "lhCrossingBeam" in log:
        cb = log["lhCrossingBeam"]
        report[ONBOARD.name] = figures(cb.timestamp_ms,
                                    np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64))
    return report
