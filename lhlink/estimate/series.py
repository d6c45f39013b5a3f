"""Position estimates in one shape, whoever made them: the Crazyflie's log, or a replay.

An :class:`EstimateSeries` carries what the analysis needs: times on the
Crazyflie's clock, positions in the Lighthouse frame, the crossing beam's
delta, and the ``lhAngle`` times (the EKF is judged only where Lighthouse data
came in). Every replay returns one (:mod:`.crossing_beam_replay`,
:mod:`.frames`, :mod:`.ekf_replay`); :func:`lhlink.estimate.replays.estimates` runs the
one an :class:`~.registry.Estimator` entry describes, as the commands do.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from .registry import CROSSING_BEAM, EKF, PulseProcessorSpec

@dataclass(frozen=True)
class FrameCounts:
    """How a replay from the deck's raw frames fared, for its report."""

    processor: PulseProcessorSpec
    frames: int  # lhUartFrame events read
    groups: int  # groups of frames close in time the pulse processor formed
    groups_used: int  # ... and found at least one block of sensors in
    sweep_pairs: dict = field(default_factory=dict)  # channel -> angle sets made


@dataclass
class EstimateSeries:
    kind: str  # CROSSING_BEAM or EKF: which filtering rule the analysis applies
    t_ms: np.ndarray  # Crazyflie clock
    position: np.ndarray  # (n, 3) m, Lighthouse frame
    delta: np.ndarray | None  # crossing beam only: mean distance of the rays, m
    # lhAngle timestamps: the EKF's "no Lighthouse data" gaps
    angle_t_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    quaternion_xyzw: np.ndarray | None = None  # (n, 4) attitude, body to Lighthouse frame, if known
    frames: FrameCounts | None = None  # a replay from frames: how its frames fared

    def __len__(self) -> int:
        return len(self.t_ms)

    def dumps(self, suffix: str) -> bytes:
        """The estimates as ``.npz`` arrays or ``.csv`` rows: ``t_ms, x, y, z`` and, for the
        crossing beam, ``delta``."""
        columns: dict[str, np.ndarray] = {"t_ms": self.t_ms, "x": self.position[:, 0], "y": self.position[:, 1],
                   "z": self.position[:, 2]}
        if self.delta is not None:
            columns["delta"] = self.delta
        if suffix == ".npz":
            buffer = io.BytesIO()
            np.savez(buffer, **columns)  # type: ignore[arg-type]  # numpy's stub: allow_pickle
            return buffer.getvalue()
        if suffix == ".csv":
            lines = [",".join(columns)]
            lines += [",".join(map(str, row)) for row in zip(*(c.tolist() for c in columns.values()))]
            return ("\n".join(lines) + "\n").encode()
        raise ValueError(f"estimates are written as .npz or .csv, not {suffix!r}")


def angle_times(log: UsdLog) -> np.ndarray:
    """The log's ``lhAngle`` timestamps (none without them)."""
    return log["lhAngle"].timestamp_ms if "lhAngle" in log else np.zeros(0)


def onboard(log: UsdLog) -> EstimateSeries:
    """The Crazyflie's own estimates: ``lhCrossingBeam`` if logged, else the EKF's state."""
    if "lhCrossingBeam" in log:
        cb = log["lhCrossingBeam"]
        pos = np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64)
        return EstimateSeries(CROSSING_BEAM, cb.timestamp_ms, pos,
                              np.asarray(cb["delta"], np.float64), angle_times(log))
    if "fixedFrequency" in log and "stateEstimate.x" in log["fixedFrequency"].fields:
        ff = log["fixedFrequency"]
        pos = np.stack([ff[f"stateEstimate.{a}"] for a in "xyz"], axis=-1).astype(np.float64)
        return EstimateSeries(EKF, ff.timestamp_ms, pos, None, angle_times(log),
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
