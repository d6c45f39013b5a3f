"""Replay the onboard crossing-beam pipeline over a recorded log's raw ``lhAngle`` stream.

In the dataset's firmware a processing cycle writes its ``lhAngle`` events
within about a millisecond, sensor by sensor, each station's two sweeps, and
a cycle holding both stations for all four sensors is followed by its
``lhCrossingBeam`` event. The replay groups the stream into those cycles,
corrects every raw angle pair with the stations' calibration, and estimates
where the firmware could. An oracle mode recomputes an estimate at each
logged ``lhCrossingBeam`` event from the latest corrected angles instead, so
the two can be compared estimate for estimate.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from lhlink.protocol.lighthouse_mem import MAX_STATIONS
from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from . import crossing_beam
from .calibration import correct
from .constants import LH1, LH2, N_SENSORS, N_SWEEPS
from .series import CROSSING_BEAM, EstimateSeries, angle_times
from .system import LighthouseSystem

CYCLE_GAP_US = 1000
"""A gap longer than this between two ``lhAngle`` events starts a new processing cycle."""
UART_FRAMES_TO_TELL = 100
"""Raw FPGA frames needed before their beam-word offsets tell LH1 from LH2."""


@dataclass
class Replay:
    corrected: np.ndarray  # per lhAngle event, the replayed correctedAngle
    estimates: EstimateSeries  # free-running: one per complete processing cycle
    oracle: EstimateSeries | None  # one per logged lhCrossingBeam event


def angle_events(log: UsdLog):
    if "lhAngle" not in log:
        raise EstimatorInputError("the log has no lhAngle events (raw Lighthouse angles)")
    return log["lhAngle"]


def _partners(sensor: np.ndarray, station: np.ndarray, sweep: np.ndarray) -> np.ndarray:
    """Each angle event's partner (its index), -1 for none: sweep 0 then sweep 1 of the same
    sensor and station, side by side, are a pair the firmware wrote together."""
    n = len(sensor)
    idx = np.arange(n)
    pair = (sensor[1:] == sensor[:-1]) & (station[1:] == station[:-1]) \
        & (sweep[:-1] == 0) & (sweep[1:] == 1)
    partner = np.full(n, -1)
    partner[:-1][pair] = idx[1:][pair]
    partner[1:][pair] = idx[:-1][pair]
    return partner


def lone_sweeps(log: UsdLog) -> np.ndarray:
    """Which ``lhAngle`` events were written without their partner sweep (a sweep the deck saw
    alone, or whose partner the onboard ring buffer dropped)."""
    a = angle_events(log)
    return _partners(a["sensor"].astype(np.int64), a["basestation"].astype(np.int64),
                     a["sweep"].astype(np.int64)) < 0


def correct_angles(log: UsdLog, system: LighthouseSystem, dtype=np.float32) -> np.ndarray:
    """The calibrated angle of every ``lhAngle`` event, as the firmware logs it.

    A sweep's partner is the other sweep of the same sensor and station next to
    it in the stream: the firmware corrects and writes a pair together. A lone
    sweep gets no correction; its ``correctedAngle`` is what its slot last held
    (NaN before any).
    """
    a = angle_events(log)
    sensor = a["sensor"].astype(np.int64)
    station = a["basestation"].astype(np.int64)
    sweep = a["sweep"].astype(np.int64)
    raw = np.asarray(a["angle"], dtype)
    n = len(raw)
    idx = np.arange(n)
    partner = _partners(sensor, station, sweep)
    has = partner >= 0
    pairs = np.empty((n, 2), dtype)
    pairs[idx, sweep] = raw
    pairs[idx[has], 1 - sweep[has]] = raw[partner[has]]
    corrected = np.full(n, np.nan, dtype)
    paired = np.flatnonzero(has)
    corrected[paired] = correct(pairs[paired], system.calibrations[station[paired]],
                                system.system_type, dtype)[np.arange(len(paired)), sweep[paired]]
    # a lone sweep is not corrected: the firmware logs the value its slot last held
    lone = np.flatnonzero(~has)
    if len(lone):
        slot = (sensor * MAX_STATIONS + station) * N_SWEEPS + sweep
        for k in np.unique(slot[lone]):
            mine = np.flatnonzero(slot == k)
            filled = np.where(has[mine], mine, -1)
            last = np.maximum.accumulate(filled)
            stale = ~has[mine] & (last >= 0)
            corrected[mine[stale]] = corrected[last[stale]]
    return corrected


FRAME_SHARE_LH2 = 0.05
"""LH2 stations' frames carry a beam-word offset in about a quarter of the deck's FPGA frames (the
dataset's LH2 logs: 22-33 %); a share above this says LH2."""
FRAME_SHARE_LH1 = 0.005
"""LH1 frames carry none, but a corrupted UART frame can (about one in 100,000 in hand-held LH1
logs): a share below this still says LH1."""
CALIBRATION_RATIO = 10.0
"""One calibration model must reproduce the logged ``correctedAngle`` this many times better."""


@dataclass(frozen=True)
class SystemTypeEvidence:
    """What a log says about the Lighthouse version it was recorded with, and how firmly.

    Two independent witnesses: the share of the deck's raw FPGA frames
    (``lhUartFrame``) that carry a beam-word offset, and which calibration
    model reproduces the logged ``correctedAngle``. Each votes only when its
    evidence is clear; the log's type is the vote they agree on (or the only
    vote), and None when neither votes or they disagree.
    """

    frames: int = 0
    frames_with_offset: int = 0
    frame_vote: int | None = None
    calibration_error_rad: dict[int, float] | None = None  # median |replayed - logged| per model
    calibration_vote: int | None = None

    @property
    def system_type(self) -> int | None:
        votes = {v for v in (self.frame_vote, self.calibration_vote) if v is not None}
        return votes.pop() if len(votes) == 1 else None

    @property
    def witnesses(self) -> str:
        """Which witnesses the verdict rests on: "frames and calibration", "frames only", ..."""
        if self.frame_vote is not None and self.frame_vote == self.calibration_vote:
            return "frames and calibration agree"
        return "frames only" if self.frame_vote is not None else "calibration only"

    def describe(self) -> str:
        """The evidence in words, for a refusal the user can check."""
        parts = []
        if self.frames:
            parts.append(f"{self.frames_with_offset / self.frames:.1%} of {self.frames} FPGA frames "
                         f"carry a beam-word offset (LH2 logs about 25 %, LH1 none)")
        if self.calibration_error_rad is not None:
            e1, e2 = self.calibration_error_rad[LH1], self.calibration_error_rad[LH2]
            verdict = (f"the LH{self.calibration_vote} calibration model fits the logged corrected "
                       f"angles" if self.calibration_vote else "calibration test undecided")
            parts.append(f"{verdict} (median error LH1 {e1:.1e}, LH2 {e2:.1e} rad)")
        return "; ".join(parts) if parts else "no evidence of the system type"


def _frame_evidence(log: UsdLog) -> tuple[int, int, int | None]:
    if "lhUartFrame" not in log or len(log["lhUartFrame"]) < UART_FRAMES_TO_TELL:
        return 0, 0, None
    offsets = log["lhUartFrame"]["offset"]
    n, hit = len(offsets), int(np.count_nonzero(offsets))
    vote = LH2 if hit > FRAME_SHARE_LH2 * n else LH1 if hit < FRAME_SHARE_LH1 * n else None
    return n, hit, vote


def _calibration_evidence(log: UsdLog, system: LighthouseSystem) -> tuple[dict | None, int | None]:
    if "lhAngle" not in log or "correctedAngle" not in log["lhAngle"].fields:
        return None, None
    a = log["lhAngle"]
    logged = a["correctedAngle"].astype(np.float64)
    error = {}
    for st in (LH1, LH2):
        probe = LighthouseSystem(st, system.origins, system.rotations, system.calibrations,
                                 system.valid)
        diff = np.abs(correct_angles(log, probe) - logged)
        error[st] = float(np.median(diff[np.isfinite(diff)])) if np.isfinite(diff).any() else np.inf
    vote = None
    for st, other in ((LH1, LH2), (LH2, LH1)):
        if error[st] * CALIBRATION_RATIO < error[other]:
            vote = st
    return error, vote


def infer_system_type(log: UsdLog, system: LighthouseSystem) -> SystemTypeEvidence:
    """Both witnesses of the log's Lighthouse version (the calibration test uses ``system``'s
    calibration with each model in turn)."""
    frames, hit, frame_vote = _frame_evidence(log)
    error, calibration_vote = _calibration_evidence(log, system)
    return SystemTypeEvidence(frames, hit, frame_vote, error, calibration_vote)


def check_system_type(log: UsdLog, system: LighthouseSystem) -> None:
    """Refuse a config whose system type contradicts the log's evidence, saying how sure it is.

    The frames alone settle the common case (they agree with the config):
    the calibration test, which replays every angle twice, runs only when
    they do not.
    """
    if _frame_evidence(log)[2] == system.system_type:
        return
    evidence = infer_system_type(log, system)
    found = evidence.system_type
    if found is not None and found != system.system_type:
        raise EstimatorInputError(f"the config is for LH{system.system_type} but the log was "
                                  f"recorded with LH{found} base stations ({evidence.witnesses}: "
                                  f"{evidence.describe()})")


def processing_cycles(t_raw: np.ndarray) -> np.ndarray:
    """The processing cycle of each ``lhAngle`` event (a new one after a gap over 1 ms)."""
    t = t_raw.astype(np.int64)
    start = np.concatenate([[True], np.diff(t) > CYCLE_GAP_US])
    return np.cumsum(start) - 1


def recorded_cycles(log: UsdLog) -> list[tuple[float, list[tuple[int, float, np.ndarray]]]]:
    """The ``lhAngle`` stream as it was processed: per cycle its last time (ms), and per station
    the time of its last sweep and its raw angles ``(4 sensors, 2 sweeps)``, NaN where missed.
    """
    a = angle_events(log)
    cycle = processing_cycles(a.timestamp_raw)
    t = a.timestamp_ms
    starts = np.flatnonzero(np.diff(cycle, prepend=-1))
    ends = np.append(starts[1:], len(cycle))
    out = []
    for s, e in zip(starts, ends):
        stations = []
        for station in np.unique(a["basestation"][s:e]):
            sel = np.arange(s, e)[a["basestation"][s:e] == station]
            raw = np.full((N_SENSORS, N_SWEEPS), np.nan, np.float32)
            raw[a["sensor"][sel], a["sweep"][sel]] = a["angle"][sel]
            stations.append((int(station), float(t[sel[-1]]), raw))
        out.append((float(t[e - 1]), stations))
    return out


def _latest(values: np.ndarray, group: np.ndarray, n_groups: int, slot: np.ndarray,
            n_slots: int, dtype) -> tuple[np.ndarray, np.ndarray]:
    """Per group, the last value written to each slot, and which slots were written."""
    flat = group * n_slots + slot
    last = np.full(n_groups * n_slots, -1)
    np.maximum.at(last, flat, np.arange(len(flat)))
    seen = last >= 0
    out = np.full(n_groups * n_slots, np.nan, dtype)
    out[seen] = values[last[seen]]
    return out.reshape(n_groups, n_slots), seen.reshape(n_groups, n_slots)


def _slots(log: UsdLog, pair: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Slot ``(sensor, station of pair, sweep)`` of every angle event; -1 off the pair."""
    a = log["lhAngle"]
    station = a["basestation"].astype(np.int64)
    which = np.where(station == pair[0], 0, np.where(station == pair[1], 1, -1))
    slot = (a["sensor"].astype(np.int64) * 2 + which) * N_SWEEPS + a["sweep"].astype(np.int64)
    return np.where(which >= 0, slot, -1), which >= 0


N_SLOTS = N_SENSORS * 2 * N_SWEEPS


def free_running(log: UsdLog, corrected: np.ndarray, system: LighthouseSystem,
                 dtype=np.float32) -> EstimateSeries:
    """An estimate for every processing cycle with all sensors' sweeps from two stations."""
    a = log["lhAngle"]
    cycle = processing_cycles(a.timestamp_raw)
    n_cycles = int(cycle[-1]) + 1 if len(cycle) else 0
    t_end = np.full(n_cycles, -np.inf)
    np.maximum.at(t_end, cycle, a.timestamp_ms)
    chosen = np.full(n_cycles, -1)
    results = []
    for k, pair in enumerate(combinations(system.stations, 2)):
        slot, on = _slots(log, pair)
        values, seen = _latest(corrected[on], cycle[on], n_cycles, slot[on], N_SLOTS, dtype)
        use = seen.all(axis=1) & (chosen < 0)
        chosen[use] = k
        if use.any():
            state = values[use].reshape(-1, N_SENSORS, 2, N_SWEEPS)
            pos, delta, ok = crossing_beam.estimate(state, system, pair, dtype)
            rows = np.flatnonzero(use)[ok]
            results.append((rows, pos[ok], delta[ok]))
    if not results:
        return EstimateSeries(CROSSING_BEAM, np.zeros(0), np.zeros((0, 3), dtype),
                              np.zeros(0, dtype), angle_times(log))
    rows = np.concatenate([r[0] for r in results])
    order = np.argsort(rows, kind="stable")
    return EstimateSeries(CROSSING_BEAM, t_end[rows[order]],
                          np.concatenate([r[1] for r in results])[order],
                          np.concatenate([r[2] for r in results])[order], angle_times(log))


def onboard_state(log: UsdLog, system: LighthouseSystem) -> tuple[np.ndarray, tuple[int, int]] | None:
    """:func:`oracle_state` of the log's own corrected angles: what the firmware held at each
    logged ``lhCrossingBeam`` estimate (None: the log lacks the angles or the estimates). They
    are the logged ``correctedAngle``, the values the firmware computed the estimate from
    (those :func:`from_earlier_sweep0` names too), where the log has them; the replay's
    :func:`correct_angles` where it does not."""
    if "lhAngle" not in log or "lhCrossingBeam" not in log:
        return None
    a = log["lhAngle"]
    held = np.asarray(a["correctedAngle"], np.float32) if "correctedAngle" in a.fields \
        else correct_angles(log, system)
    return oracle_state(log, held, system)


def oracle_state(log: UsdLog, corrected: np.ndarray, system: LighthouseSystem,
                 dtype=np.float32) -> tuple[np.ndarray, tuple[int, int]] | None:
    """At each logged ``lhCrossingBeam`` event, the latest corrected angles
    ``(event, sensor, 2 stations, 2 sweeps)`` of the station pair the estimate used."""
    if "lhCrossingBeam" not in log or len(system.stations) < 2:
        return None
    names = [et.name for et in log.event_types]
    is_angle = log.record_event == names.index("lhAngle")
    at_beam = log.record_event == names.index("lhCrossingBeam")
    n_before = np.cumsum(is_angle)[at_beam]  # angle events written before each estimate
    pair = (system.stations[0], system.stations[1])
    slot, on = _slots(log, pair)
    idx = np.arange(len(slot))
    state = np.full((len(n_before), N_SLOTS), np.nan, dtype)
    for s in range(N_SLOTS):
        latest = np.maximum.accumulate(np.where(slot == s, idx, -1))
        pick = latest[np.maximum(n_before - 1, 0)]
        pick = np.where(n_before > 0, pick, -1)
        state[pick >= 0, s] = corrected[pick[pick >= 0]]
    return state.reshape(-1, N_SENSORS, 2, N_SWEEPS), pair


def oracle(log: UsdLog, corrected: np.ndarray, system: LighthouseSystem,
           dtype=np.float32) -> EstimateSeries | None:
    """At each logged ``lhCrossingBeam`` event, the estimate from the latest corrected angles."""
    found = oracle_state(log, corrected, system, dtype)
    if found is None:
        return None
    state, pair = found
    pos, delta, _ = crossing_beam.estimate(state, system, pair, dtype)
    return EstimateSeries(CROSSING_BEAM, log["lhCrossingBeam"].timestamp_ms, pos, delta,
                          angle_times(log))


def replay(log: UsdLog, system: LighthouseSystem, dtype=np.float32) -> Replay:
    """Corrected angles, free-running estimates and oracle estimates for a whole log."""
    check_system_type(log, system)
    corrected = correct_angles(log, system, dtype)
    return Replay(corrected, free_running(log, corrected, system, dtype),
                  oracle(log, corrected, system, dtype))


ANGLE_TOLERANCE_RAD = 1e-6
"""A replayed corrected angle this close to the logged one is the firmware's (float32 rounding)."""
EARLIER_SWEEPS = 8
"""How many of a slot's sweep-0 angles before a written pair :func:`from_earlier_sweep0` tries."""


def from_earlier_sweep0(log: UsdLog, system: LighthouseSystem, corrected: np.ndarray,
                        dtype=np.float32) -> np.ndarray:
    """Which events of written pairs the firmware corrected from an earlier sweep-0 angle of
    their slot than the one written beside them, so no replay of the written pair can
    reproduce them.

    The firmware corrects a pair from the angles its slot holds when the second sweep
    arrives; a newer sweep 0 can reach the slot before the events are written, and the write
    then shows the new sweep-0 angle beside the old correction (hand-held logs, where the
    ring buffer overflows). Nothing in the written pair tells these apart from the pairs
    corrected as written (a repeated sweep-1 angle, or a lone sweep 0 just before, is common
    in both), so the replay keeps the written pair, and this names, for a comparison, the
    pairs the replay misses whose logged correction is the calibration of an earlier sweep-0
    angle the log holds for that slot (since the slot's previous pair, that pair's
    included) with the written sweep-1 angle, to ``ANGLE_TOLERANCE_RAD``: a rule that a
    wrong calibration cannot meet.
    """
    a = angle_events(log)
    sensor, station, sweep = (a[k].astype(np.int64) for k in ("sensor", "basestation", "sweep"))
    raw = np.asarray(a["angle"], dtype)
    logged = np.asarray(a["correctedAngle"], np.float64)
    partner = _partners(sensor, station, sweep)
    missed = np.abs(corrected.astype(np.float64) - logged) > ANGLE_TOLERANCE_RAD
    found = np.zeros(len(raw), bool)
    firsts = np.flatnonzero((partner >= 0) & (sweep == 0))
    firsts = firsts[missed[firsts] | missed[partner[firsts]]]
    if not len(firsts):
        return found
    slot = sensor * MAX_STATIONS + station
    tried_first, tried_raw0 = [], []
    for k in np.unique(slot[firsts]):
        zeros = np.flatnonzero((slot == k) & (sweep == 0))  # the slot's sweep-0 events, in order
        at = np.searchsorted(zeros, firsts[slot[firsts] == k])
        pair_at = np.where(partner[zeros] >= 0, np.arange(len(zeros)), -1)
        previous = np.concatenate([[-1], np.maximum.accumulate(pair_at)[:-1]])[at]
        for first, end, start in zip(zeros[at], at, np.maximum(previous, at - EARLIER_SWEEPS)):
            for c in zeros[max(start, 0):end]:
                tried_first.append(first)
                tried_raw0.append(raw[c])
    if not tried_first:
        return found
    first = np.asarray(tried_first)
    second = partner[first]
    pairs = np.stack([np.asarray(tried_raw0, dtype), raw[second]], axis=-1)
    again = correct(pairs, system.calibrations[station[first]], system.system_type, dtype)
    fits = np.all(np.abs(again.astype(np.float64) - np.stack([logged[first], logged[second]], -1))
                  <= ANGLE_TOLERANCE_RAD, axis=-1)
    found[first[fits]] = found[second[fits]] = True
    return found


def angle_agreement(log: UsdLog, system: LighthouseSystem, corrected: np.ndarray) -> dict:
    """How the replayed corrected angles match the logged ones, and why those that do not.

    Written pairs should match bit for bit, except those :func:`from_earlier_sweep0` names
    (``pairs.from_earlier_sweep0``; ``pairs.differ`` counts the rest, which no rule
    explains). A lone sweep logs what its slot last held, which the log shows only where
    the slot's last correction was written (``lone``). ``not_comparable``: events without a
    replayed value (a lone sweep before any written pair of its slot: the log does not say
    what the slot held) or without a logged one (NaN); the maximum error leaves them out.
    """
    logged = log["lhAngle"]["correctedAngle"].astype(np.float64)
    err = np.abs(corrected.astype(np.float64) - logged)
    comparable = np.isfinite(err)
    within = err <= ANGLE_TOLERANCE_RAD
    lone = lone_sweeps(log)
    earlier = from_earlier_sweep0(log, system, corrected) & ~within
    paired = ~lone & comparable
    return {"n": int(len(err)),
            "max_abs_err_rad": float(err[comparable].max()) if comparable.any() else np.nan,
            "frac_within_1e-6": float(within.mean()) if len(err) else np.nan,
            "not_comparable": int((~comparable).sum()),
            "pairs": {"n": int((~lone).sum()), "reproduced": int((paired & within).sum()),
                      "from_earlier_sweep0": int(earlier.sum()),
                      "differ": int((paired & ~within & ~earlier).sum())},
            "lone": {"n": int(lone.sum()), "reproduced": int((lone & within).sum())}}


def compare(result: Replay, log: UsdLog, system: LighthouseSystem) -> dict:
    """How the replay matches what the Crazyflie computed onboard (the CLI's --json)."""
    a = log["lhAngle"]
    out = {}
    if "correctedAngle" in a.fields:
        out["corrected_angle"] = angle_agreement(log, system, result.corrected)
    beam: dict = {"onboard_count": len(log["lhCrossingBeam"]) if "lhCrossingBeam" in log.events else 0,
            "replayed_count": int(len(result.estimates.t_ms))}
    if result.oracle is not None:
        cb = log["lhCrossingBeam"]
        ref = np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64)
        err = np.linalg.norm(result.oracle.position - ref, axis=1)
        err = np.where(np.isnan(err), np.inf, err)
        delta_err = np.abs(result.oracle.delta - cb["delta"])
        beam["oracle"] = {"n": int(len(err)), "max_err_m": float(err.max()),
                          "median_err_m": float(np.median(err)),
                          "frac_within_1e-5": float((err <= 1e-5).mean()),
                          "delta_frac_within_1e-5": float((delta_err <= 1e-5).mean())}
    out["crossing_beam"] = beam
    return out
