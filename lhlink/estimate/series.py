"""Position estimates in one shape, whoever made them: the Crazyflie's log, or a replay.

An :class:`EstimateSeries` carries what the analysis needs: times on the
Crazyflie's clock, positions in the Lighthouse frame, the crossing beam's
delta, and the sweep angles' times (the EKF is judged only where Lighthouse
data came in). The firmware build that wrote a log is told from its header
(:func:`log_build`): the dataset's 2021 build logs its crossing beam as
``lhCrossingBeam`` and its angles as ``lhAngle``, 2026.08 the crossing beam as
``estPosition`` with ``lighthouse.x/y/z/delta`` and the EKF's sweeps as
``estSweepAngle``. Every replay returns one (:mod:`.crossing_beam_replay`,
:mod:`.frames`, :mod:`.ekf_replay`); :func:`lhlink.estimate.replays.estimates` runs the
one an :class:`~.registry.Estimator` entry describes, as the commands do.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

from lhlink.protocol.events import LIGHTHOUSE_EVENTS, POSITION_SOURCE_LIGHTHOUSE, build_of_log
from lhlink.protocol.firmware import BUILDS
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
    # the sweep angles' timestamps (lhAngle, estSweepAngle): the EKF's "no Lighthouse data" gaps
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


def log_build(log: UsdLog) -> str | None:
    """The firmware build that wrote ``log``, told from the triggers its header declares and
    their ids (:func:`lhlink.protocol.events.build_of_log`); None when they do not tell."""
    return build_of_log({t.name: t.id for t in log.event_types})


def _candidates(log: UsdLog) -> tuple[str, ...]:
    """The builds whose triggers to look for in ``log``: its own, or each when it does not tell."""
    build = log_build(log)
    return BUILDS if build is None else (build,)


def angle_times(log: UsdLog) -> np.ndarray:
    """The timestamps of the log's sweep angles (``lhAngle``, or 2026.08's ``estSweepAngle``;
    none without them)."""
    for build in _candidates(log):
        name = LIGHTHOUSE_EVENTS[build].sweep_angles
        if name in log:
            return log[name].timestamp_ms
    return np.zeros(0)


_PAYLOAD = ("x", "y", "z", "delta")  # lhCrossingBeam's fields


def _crossing_beam(log: UsdLog, build: str) -> EstimateSeries | None:
    """The crossing beam's logged estimates in ``build``'s trigger, None if it logged none (a
    recording of the EKF). ``estPosition`` counts only from the Lighthouse deck (its
    ``source``), and must carry ``lighthouse.x/y/z/delta``: the firmware's event alone says
    only that an estimate was made."""
    lh = LIGHTHOUSE_EVENTS[build]
    if lh.crossing_beam not in log:
        return None
    event = log[lh.crossing_beam]
    keep = event["source"] == POSITION_SOURCE_LIGHTHOUSE if "source" in event.fields \
        else np.ones(len(event), bool)
    if not keep.any():
        return None
    # a field the events lack raises LogFieldError, naming the event and the field
    x, y, z, delta = (np.asarray(event[n], np.float64)[keep]
                      for n in lh.crossing_beam_variables or _PAYLOAD)
    return EstimateSeries(CROSSING_BEAM, event.timestamp_ms[keep], np.stack([x, y, z], axis=-1),
                          delta, angle_times(log))


def onboard(log: UsdLog) -> EstimateSeries:
    """The Crazyflie's own estimates: the crossing beam's if logged (``lhCrossingBeam``, or
    2026.08's ``estPosition`` with ``lighthouse.x/y/z/delta``), else the EKF's state."""
    for build in _candidates(log):
        found = _crossing_beam(log, build)
        if found is not None:
            return found
    if "fixedFrequency" in log and "stateEstimate.x" in log["fixedFrequency"].fields:
        ff = log["fixedFrequency"]
        pos = np.stack([ff[f"stateEstimate.{a}"] for a in "xyz"], axis=-1).astype(np.float64)
        return EstimateSeries(EKF, ff.timestamp_ms, pos, None, angle_times(log),
                              logged_quaternion(log))
    events = " or ".join(sorted({LIGHTHOUSE_EVENTS[b].crossing_beam for b in BUILDS}))
    raise EstimatorInputError(f"the log has neither the crossing beam's estimates ({events} "
                              "events) nor stateEstimate in fixedFrequency")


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
