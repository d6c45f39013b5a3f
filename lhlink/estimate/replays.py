"""The estimates an :class:`~lhlink.estimate.registry.Estimator` names, for a log: the logged
ones, or the replay it stands for. Above the replays, which return
:class:`~lhlink.estimate.series.EstimateSeries`, so nothing below imports back up."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from . import crossing_beam_replay, ekf_replay, frames, replay_v2
from .registry import ONBOARD, Estimator
from .series import CROSSING_BEAM, EstimateSeries, onboard
from .system import LighthouseSystem


def estimates(log: UsdLog, estimator: Estimator = ONBOARD, system: LighthouseSystem | None = None,
              dtype=np.float32) -> EstimateSeries:
    """The estimates ``estimator`` gives for a log, in float64 (a replay computes in ``dtype``).

    The replays need the recording's stations (``system``) and refuse a
    config whose system type contradicts the log.
    """
    if estimator.onboard:
        return onboard(log)
    if system is None:
        raise EstimatorInputError(f"{estimator.name} needs the folder's system-config.yaml")
    if estimator.pulse_processor is not None:
        crossing_beam_replay.check_system_type(log, system)
        found = frames.replay_frames(log, system, estimator.pulse_processor, dtype,
                                     estimator.compensate_motion)
    elif estimator.kind == CROSSING_BEAM and replay_v2.is_v2_log(log):
        found = replay_v2.crossing_beam(log, system)  # 2026.08: from the estimates' own angles
    elif estimator.kind == CROSSING_BEAM:
        found = crossing_beam_replay.replay(log, system, dtype).estimates
    else:
        crossing_beam_replay.check_system_type(log, system)
        found = ekf_replay.replay_ekf(log, system, dtype=dtype)
    delta = None if found.delta is None else np.asarray(found.delta, np.float64)
    return replace(found, t_ms=np.asarray(found.t_ms, np.float64),
                   position=np.asarray(found.position, np.float64), delta=delta)
