"""The position estimates a log holds (or a replay makes), in one shape for the analysis."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import LhlinkError

CROSSING_BEAM, EKF = "crossing-beam", "ekf"


class AnalysisInputError(LhlinkError):
    """A log or mocap file lacks what the analysis needs."""


@dataclass
class EstimateSeries:
    kind: str  # CROSSING_BEAM or EKF: which filtering rule applies
    t_ms: np.ndarray  # Crazyflie clock
    position: np.ndarray  # (n, 3) m, Lighthouse frame
    delta: np.ndarray | None  # crossing beam only
    angle_t_ms: np.ndarray  # lhAngle timestamps: the EKF's "no Lighthouse data" gaps

    def __len__(self) -> int:
        return len(self.t_ms)


def _angle_times(log: UsdLog) -> np.ndarray:
    return log["lhAngle"].timestamp_ms if "lhAngle" in log else np.zeros(0)


def onboard(log: UsdLog) -> EstimateSeries:
    """The Crazyflie's own estimates: ``lhCrossingBeam`` if logged, else the EKF's state."""
    if "lhCrossingBeam" in log:
        cb = log["lhCrossingBeam"]
        pos = np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64)
        return EstimateSeries(CROSSING_BEAM, cb.timestamp_ms, pos,
                              np.asarray(cb["delta"], np.float64), _angle_times(log))
    if "fixedFrequency" in log and "stateEstimate.x" in log["fixedFrequency"].fields:
        ff = log["fixedFrequency"]
        pos = np.stack([ff[f"stateEstimate.{a}"] for a in "xyz"], axis=-1).astype(np.float64)
        return EstimateSeries(EKF, ff.timestamp_ms, pos, None, _angle_times(log))
    raise AnalysisInputError("the log has neither lhCrossingBeam events nor stateEstimate in "
                             "fixedFrequency")


def from_crossing_beam(log: UsdLog, t_ms, position, delta) -> EstimateSeries:
    """Replayed crossing-beam estimates, analysed under the crossing-beam rules."""
    return EstimateSeries(CROSSING_BEAM, np.asarray(t_ms, np.float64),
                          np.asarray(position, np.float64), np.asarray(delta, np.float64),
                          _angle_times(log))


def sync_events(log: UsdLog) -> tuple[float, float]:
    """Crazyflie times (ms) the active-marker LEDs went on and off: the clock-sync events."""
    if "activeMarkerModeChanged" not in log:
        raise AnalysisInputError("the log has no activeMarkerModeChanged events (LED sync)")
    amm = log["activeMarkerModeChanged"]
    mode, t = np.asarray(amm["mode"]), amm.timestamp_ms
    on = np.flatnonzero(mode == 1)
    if not len(on):
        raise AnalysisInputError("the log never switched the active-marker LEDs on")
    off = np.flatnonzero((mode == 0) & (np.arange(len(mode)) > on[0]))
    if not len(off):
        raise AnalysisInputError("the log never switched the active-marker LEDs off after on")
    return float(t[on[0]]), float(t[off[0]])
