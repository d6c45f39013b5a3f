"""How many estimates an estimator gives, in the two figures that are easily confused: the
paper's frequency (mean and std of 1/dt, dominated by the short gaps) and the estimates per
second (count over span)."""
from __future__ import annotations

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ...estimate.frames import FrameReplay
from .metrics import precision


def frames_versus_onboard(result: FrameReplay, log: UsdLog) -> dict:
    """Estimates from frames beside the onboard ones: counts, estimates per second (count
    over span) and the paper's frequency figure (mean and std of 1/dt), never confused."""
    def figures(t_ms, position):
        pr = precision([t_ms], [position])
        return {"count": int(len(t_ms)), "per_s": pr.per_s, "freq_mean_hz": pr.freq_mean_hz,
                "freq_std_hz": pr.freq_std_hz, "jitter_mm": pr.jitter_mm}

    e = result.estimates
    report = {"processor": result.processor, "frames": result.frames, "groups": result.groups,
              "groups_used": result.groups_used,
              "angle_sets": {str(ch): n for ch, n in sorted(result.sweep_pairs.items())},
              "from_frames": figures(e.t_ms, np.asarray(e.position, np.float64))}
    if "lhCrossingBeam" in log:
        cb = log["lhCrossingBeam"]
        report["onboard"] = figures(cb.timestamp_ms,
                                    np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64))
    return report
