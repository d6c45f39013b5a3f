"""Position estimates in one shape, whoever made them: the Crazyflie's log, or a replay.

An :class:`EstimateSeries` carries what the analysis needs: times on the
Crazyflie's clock, positions in the Lighthouse frame, the crossing beam's
delta, and the ``lhAngle`` times (the EKF is judged only where Lighthouse data
came in). :func:`estimates` picks the estimator by name, as the commands do.
"""
from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from .system import LighthouseSystem

CROSSING_BEAM, EKF = "crossing-beam", "ekf"
FRAME_ESTIMATORS = {"replay-frames": ("firmware", False), "replay-frames-relaxed": ("relaxed", False),
                    "replay-frames-three-sensor": ("three-sensor", False),
                    "replay-frames-compensated": ("relaxed", True)}
ESTIMATORS = ("onboard", "replay-cb", "replay-ekf", *FRAME_ESTIMATORS)
"""The logged onboard estimates, or an offline replay of the crossing beam or the EKF from the
logged sweep angles, or of the crossing beam from the deck's raw frames (LH2) with the
firmware's pulse processor or a less conservative one (:mod:`.frames`), the last also with
each estimate moved back by the shift the deck's motion between its sweeps gave it
(:mod:`.motion`)."""


@dataclass
class EstimateSeries:
    kind: str  # CROSSING_BEAM or EKF: which filtering rule the analysis applies
    t_ms: np.ndarray  # Crazyflie clock
    position: np.ndarray  # (n, 3) m, Lighthouse frame
    delta: np.ndarray | None  # crossing beam only: mean distance of the rays, m
    angle_t_ms: np.ndarray  # lhAngle timestamps: the EKF's "no Lighthouse data" gaps
    quaternion_xyzw: np.ndarray | None = None  # (n, 4) attitude, body to Lighthouse frame, if known

    def __len__(self) -> int:
        return len(self.t_ms)

    def dumps(self, suffix: str) -> bytes:
        """The estimates as ``.npz`` arrays or ``.csv`` rows: ``t_ms, x, y, z`` and, for the
        crossing beam, ``delta``."""
        columns = {"t_ms": self.t_ms, "x": self.position[:, 0], "y": self.position[:, 1],
                   "z": self.position[:, 2]}
        if self.delta is not None:
            columns["delta"] = self.delta
        if suffix == ".npz":
            buffer = io.BytesIO()
            np.savez(buffer, **columns)
            return buffer.getvalue()
        if suffix == ".csv":
            lines = [",".join(columns)]
            lines += [",".join(map(str, row)) for row in zip(*(c.tolist() for c in columns.values()))]
            return ("\n".join(lines) + "\n").encode()
        raise ValueError(f"estimates are written as .npz or .csv, not {suffix!r}")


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
        return EstimateSeries(EKF, ff.timestamp_ms, pos, None, _angle_times(log),
                              logged_quaternion(log))
    raise EstimatorInputError("the log has neither lhCrossingBeam events nor stateEstimate in "
                              "fixedFrequency")


LOGGED_QUATERNIONS = (tuple(f"stateEstimate.q{a}" for a in "xyzw"),
                      tuple(f"kalman.q{i}" for i in (1, 2, 3, 0)))
"""The firmware's attitude log variables, x, y, z, w: the state estimate's, or the EKF's own
(``kalman.q0`` is w). The public dataset's logs hold neither."""


def logged_quaternion(log: UsdLog) -> np.ndarray | None:
    """The attitude logged beside the EKF's position in ``fixedFrequency``, ``(n, 4)`` x, y, z,
    w, unit length; None when the log holds none."""
    fields = log["fixedFrequency"].fields if "fixedFrequency" in log else {}
    for names in LOGGED_QUATERNIONS:
        if all(n in fields for n in names):
            q = np.stack([fields[n] for n in names], axis=-1).astype(np.float64)
            norm = np.linalg.norm(q, axis=1, keepdims=True)
            return np.divide(q, norm, out=np.full_like(q, np.nan), where=norm > 0)
    return None


def estimates(log: UsdLog, estimator: str = "onboard", system: LighthouseSystem | None = None,
              dtype=np.float32) -> EstimateSeries:
    """The estimates ``estimator`` (one of :data:`ESTIMATORS`) gives for a log.

    The replays need the recording's stations (``system``) and refuse a
    config whose system type contradicts the log.
    """
    from . import crossing_beam_replay, ekf_replay, frames
    if estimator == "onboard":
        return onboard(log)
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r} (one of {', '.join(ESTIMATORS)})")
    if system is None:
        raise EstimatorInputError(f"{estimator} needs the folder's system-config.yaml")
    if estimator in FRAME_ESTIMATORS:
        crossing_beam_replay.check_system_type(log, system)
        processor, compensate = FRAME_ESTIMATORS[estimator]
        e = frames.replay_frames(log, system, processor, dtype, compensate).estimates
        return EstimateSeries(CROSSING_BEAM, np.asarray(e.t_ms, np.float64),
                              np.asarray(e.position, np.float64), np.asarray(e.delta, np.float64),
                              _angle_times(log))
    if estimator == "replay-cb":
        e = crossing_beam_replay.replay(log, system, dtype).estimates
        return EstimateSeries(CROSSING_BEAM, np.asarray(e.t_ms, np.float64),
                              np.asarray(e.position, np.float64), np.asarray(e.delta, np.float64),
                              _angle_times(log))
    crossing_beam_replay.check_system_type(log, system)
    e = ekf_replay.replay_ekf(log, system, dtype=dtype)
    return EstimateSeries(EKF, e.t_ms, e.position, None, _angle_times(log), e.quaternion_xyzw)
