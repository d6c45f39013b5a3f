"""Firmware 2026.08's LH2 pulse processor (pulse_processor_v2.c, lhlink.estimate.pulse_v2) on
synthetic FPGA frames of four stations with known angles: the angles come back, and each lost or
odd frame costs what the firmware's rules say (each case names its rule), nothing more."""
from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import SCENE_CONFIG
from lhlink.errors import EstimatorInputError
from lhlink.estimate import calibration, frames, ootx, pulse_v2
from lhlink.estimate.constants import LH2
from lhlink.estimate.frames import CYCLE_PERIODS, MASK, Frame
from lhlink.estimate.pulse_v2 import V1, V2
from lhlink.estimate.registry import LH2_FIRMWARE, LH2_FIRMWARE_2026, RELAXED
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.decks import fpga
from lhlink.protocol import system_config
from lhlink.protocol.lighthouse_mem import Calibration, SweepCalibration

SYSTEM = LighthouseSystem.from_config(system_config.load(SCENE_CONFIG))
FOUR = (0, 1, 2, 15)  # four stations, one on the highest channel
SLOT = 600_000  # ticks: a revolution of one station at a time leaves 10000-tick gaps everywhere
WORKSPACE_GAP = frames.MAX_TICKS_SENSOR_TO_SENSOR


def tick_rad(channel: int) -> float:
    return 2 * np.pi / CYCLE_PERIODS[channel]


def deck_angles(rng, n=1) -> np.ndarray:
    """``n`` revolutions' sweep angles ``(n, sensor, sweep)`` of a deck seen from a station: the
    two planes' angles apart by at most 0.6 rad (within 45 degrees of elevation), the sensors
    within 0.008 rad of each other (a few centimetres at a few metres)."""
    h = rng.uniform(-1.0, 1.0, (n, 1, 1))
    d = rng.uniform(-0.6, 0.6, (n, 1, 1))
    return h + np.concatenate([-d, d], axis=2) / 2 + rng.uniform(-0.004, 0.004, (n, 4, 2))


def sweep_frames(channel, sweep, zero, angles, offset_at=(1,), drop=(), undecoded=(),
                 slow_bit=0) -> list[tuple[int, Frame]]:
    """One sweep's frames in the FPGA's order (by hit), each with its tick: the rotor at zero at
    tick ``zero`` (the FPGA's clock, unwrapped), the first frame without a channel (the FPGA
    needs a second sensor's bits), the beam-word offset (6 MHz: a multiple of 4 ticks) on the
    frames ``offset_at`` (by arrival), the sensors in ``drop`` not hit, the frames ``undecoded``
    with neither channel nor offset (their beam word did not decode)."""
    offsets = fpga.sweep_offsets(angles, channel)[:, sweep]
    hits = sorted((o, s) for s, o in enumerate(offsets) if s not in drop)
    out = []
    for k, (o, sensor) in enumerate(hits):
        tick = zero + int(round(o))
        decoded = k not in undecoded
        offset = int(round(o / fpga.OFFSET_UNIT)) * fpga.OFFSET_UNIT \
            if k in offset_at and decoded else 0
        out.append((tick, Frame(sensor, channel if k and decoded else None, offset, tick & MASK,
                                tick // 24, slow_bit=slow_bit)))
    return out


def schedule(zeros: dict, angles: dict, change=None) -> tuple[list[Frame], dict]:
    """Every revolution's frames, in arrival order: ``zeros[(channel, rev)]`` the rotor's zero
    (unwrapped ticks), ``angles[(channel, rev)]`` ``(sensor, sweep)``; ``change[(channel, rev,
    sweep)]`` keyword arguments for :func:`sweep_frames`. Also returned: each frame's sweep
    ``(channel, rev, sweep)`` by the frame's id."""
    rows, owner = [], {}
    for (ch, rev), zero in zeros.items():
        for sweep in (0, 1):
            kwargs = (change or {}).get((ch, rev, sweep), {})
            for tick, f in sweep_frames(ch, sweep, zero, angles[ch, rev], **kwargs):
                rows.append((tick, f))
                owner[id(f)] = (ch, rev, sweep)
    rows.sort(key=lambda r: r[0])
    return [f for _, f in rows], owner


def one_at_a_time(channels, revolutions, first_tick, rng):
    """Each station's revolutions in turn, ``SLOT`` ticks apart: no two stations' sweeps share a
    workspace. The first revolution's rotor zero is ``first_tick``."""
    zeros = {(ch, r): first_tick + (r * len(channels) + k) * SLOT
             for r in range(revolutions) for k, ch in enumerate(channels)}
    angles = {key: deck_angles(rng)[0] for key in zeros}
    return zeros, angles


def reported(frame_list, max_n_bs=16, spec=LH2_FIRMWARE_2026):
    return pulse_v2.station_frames(frame_list, SYSTEM, spec, max_n_bs)


def revolution_of(owner, frame_list, t_us, channel):
    """The revolution whose second sweep's last frame came last before a report at ``t_us``."""
    done = [owner[id(f)][1] for f in frame_list
            if f.t_us <= t_us and owner[id(f)][0] == channel and owner[id(f)][2] == 1]
    return done[-1]


def close_workspace(frame_list, after: int = 5 * SLOT) -> list[Frame]:
    """A lone frame long after the last one: it closes the last workspace (onboard a later frame
    would), and being alone makes no block."""
    last = frame_list[-1]
    return frame_list + [Frame(0, None, 0, (last.ts + after) & MASK, last.t_us + after // 24)]


# --- the angles come back ------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_four_stations_angles_come_back_within_two_ticks(seed):
    """Four stations (channels 0, 1, 2 and 15; CONFIG_DECK_LIGHTHOUSE_MAX_N_BS 16), random
    angles every revolution, timestamps that wrap the FPGA's 24 bits, each sweep in a workspace
    of its own, the frames as the mock's FPGA makes them (fpga.revolution_frames: hits lost
    behind close ones, channels and offsets decoded at the measured rates). A revolution comes
    back exactly when both its sweeps made a block (processWorkspaceBlock: four sensors, a
    channel, exactly one offset), each angle within two ticks of what the frames' timestamps
    say (the offset counts at 6 MHz: the rotor's zero is known to +-2 ticks) and 2.5 of the
    drawn angle."""
    rng = np.random.default_rng(seed)
    first = int(rng.integers(1000, 1 << 24))
    zeros, angles = one_at_a_time(FOUR, 12, first, rng)
    frame_list, expected, by_sweep = [], set(), {}
    for (ch, rev), zero in sorted(zeros.items(), key=lambda kv: kv[1]):
        for sweep in (0, 1):
            fs = fpga.revolution_frames(angles[ch, rev], ch, zero, zero / 24, rng, (sweep,))
            frame_list += fs
            by_sweep[ch, rev, sweep] = fs
        if all(len(fs) == 4 and any(f.channel is not None for f in fs)
               and sum(1 for f in fs if f.offset) == 1
               for fs in (by_sweep[ch, rev, 0], by_sweep[ch, rev, 1])):
            expected.add((ch, rev))
    frame_list = close_workspace(frame_list)
    p, out = reported(frame_list)
    got = {}
    for t_us, ch, raw in out:
        rev = max(r for (c, r) in zeros if c == ch and zeros[c, r] / 24 < t_us)
        assert (ch, rev) not in got
        got[ch, rev] = raw
    assert set(got) == expected and len(expected) >= 15  # about half: the FPGA loses many
    for (ch, rev), raw in got.items():
        assert raw.dtype == np.float32 and raw.shape == (4, 2)
        hit = np.full((4, 2), np.nan)
        for sweep in (0, 1):
            for f in by_sweep[ch, rev, sweep]:
                hit[f.sensor, sweep] = (f.ts - zeros[ch, rev]) & MASK
        carried = hit * tick_rad(ch) - np.pi + np.array([np.pi / 3, -np.pi / 3])
        assert np.abs(raw - carried).max() <= 2 * tick_rad(ch) + 1e-6
        assert np.abs(raw - angles[ch, rev]).max() <= 2.5 * tick_rad(ch) + 1e-6
    assert p.out == []  # no trigger of its own: 2026.08's core estimates


def _workspaces(frame_list, owner):
    """The sweeps of each workspace, in order (processFrame: a frame more than
    MAX_TICKS_SENSOR_TO_SENSOR from the one before starts a new one), with whether its frames
    interleave (a sweep's frames not all together)."""
    groups, current, last = [], [], None
    for f in frame_list:
        if last is not None and frames._abs_diff_larger(f.ts, last, WORKSPACE_GAP):
            groups.append(current)
            current = []
        current.append(owner[id(f)])
        last = f.ts
    groups.append(current)
    out = []
    for g in groups:
        order = list(dict.fromkeys(g))
        runs = sum(1 for k in range(len(g)) if k == 0 or g[k] != g[k - 1])
        out.append((order, runs > len(order)))
    return out


def _shared(frame_list, owner):
    """The workspaces holding more than one sweep (see :func:`_workspaces`)."""
    return [w for w in _workspaces(frame_list, owner) if len(w[0]) > 1]


@pytest.mark.parametrize("seed", range(4))
def test_four_rotors_turning_together_lose_what_the_workspace_rules_say(seed):
    """Four stations at their true rates (channels 0-3: 1000-5000 ticks apart per revolution)
    for a second, clean frames, random angles: their sweeps drift past each other. Per
    workspace (frames within MAX_TICKS_SENSOR_TO_SENSOR of the one before): one sweep makes a
    block; two sweeps one after the other make two (processWorkspace); two interleaved make
    blocks of mixed sensors and channels, and one bad block rejects the workspace; three or more
    overflow its eight slots (storePulse fails: the workspace is cleared, the frame dropped, and
    what follows is no whole number of blocks). A revolution pairs when both its sweeps made a
    block (isBlockPairGood), and a workspace reports only its last pairing (handleAngles's
    out-parameters), the others' angles left in the result struct."""
    rng = np.random.default_rng(100 + seed)
    channels = (0, 1, 2, 3)
    first = int(rng.integers(1000, 1 << 24))
    phases = rng.uniform(0, 1, len(channels))
    zeros = {(ch, r): first + int(phases[k] * CYCLE_PERIODS[ch]) + r * CYCLE_PERIODS[ch]
             for k, ch in enumerate(channels) for r in range(50)}
    angles = {key: deck_angles(rng)[0] for key in zeros}
    frame_list, owner = schedule(zeros, angles)
    workspaces = _workspaces(frame_list, owner)[:-1]  # the last one is never closed
    good = set()
    for sweeps, interleaved in workspaces:
        if len(sweeps) == 1 or (len(sweeps) == 2 and not interleaved):
            good.update(sweeps)
    expected, left_in_result = [], []
    for sweeps, _ in workspaces:
        paired = [(ch, rev) for ch, rev, sweep in sweeps
                  if sweep == 1 and {(ch, rev, 0), (ch, rev, 1)} <= good]
        expected += paired[-1:]
        left_in_result += paired[:-1]
    p, out = reported(frame_list, max_n_bs=4)
    got = [(ch, revolution_of(owner, frame_list, t_us, ch)) for t_us, ch, _ in out]
    assert got == expected
    assert len(expected) + len(left_in_result) == sum(p.pairs.values())
    lost = 4 * 50 - len(expected)
    assert 0 < lost < 4 * 50 / 2, lost  # the rules do cost something, and not most
    for (ch, rev), (_, _, raw) in zip(got, out):
        assert np.abs(raw - angles[ch, rev]).max() <= 2.5 * tick_rad(ch) + 1e-6


def test_where_2021_and_2026_share_their_rules_they_give_the_same_angles():
    """Two stations on channels 0 and 1, clean frames: the dataset build's port
    (frames.PulseProcessor) and 2026.08's report the same stations at the same frames with the
    same float32 angles, bit for bit."""
    rng = np.random.default_rng(7)
    zeros, angles = one_at_a_time((0, 1), 10, 5000, rng)
    frame_list, _ = schedule(zeros, angles)
    old = []
    p2021 = frames.PulseProcessor(SYSTEM, LH2_FIRMWARE, lambda *a: old.append(a))
    for f in frame_list:
        p2021.feed(f)
    _, new = reported(frame_list)
    assert len(new) == len(old) == 2 * 10 - 1
    for (c0, t0, r0), (t1, c1, r1) in zip(old, new):
        assert (t0, c0) == (t1, c1) and r0.tobytes() == r1.tobytes()


# --- what a lost or odd frame costs ----------------------------------------------------------------

def _isolated(change=None, channels=FOUR, revolutions=6, seed=3, max_n_bs=16):
    rng = np.random.default_rng(seed)
    zeros, angles = one_at_a_time(channels, revolutions, 50_000, rng)
    frame_list, owner = schedule(zeros, angles, change)
    p, out = reported(close_workspace(frame_list), max_n_bs)
    return {(ch, revolution_of(owner, frame_list, t, ch)) for t, ch, _ in out}, p, zeros


ALL = {(ch, rev) for ch in FOUR for rev in range(6)}


@pytest.mark.parametrize("sweep", [0, 1])
@pytest.mark.parametrize("sensor", [0, 3])
def test_a_missed_sensor_costs_that_revolution_only(sweep, sensor):
    """A sweep three sensors saw: its workspace holds three frames, fewer than a block
    (processWorkspace), so its revolution is lost; the next pairs as usual (the stored block is
    replaced by the next revolution's first sweep, isBlockPairGood on the rotor's zero)."""
    got, _, _ = _isolated({(2, 3, sweep): {"drop": (sensor,)}})
    assert got == ALL - {(2, 3)}


@pytest.mark.parametrize("frame", [2, 3])
def test_a_frame_whose_beam_word_did_not_decode_costs_nothing_if_it_carried_no_offset(frame):
    """processWorkspaceBlock takes a block's channel from any frame that has one (and
    augmentFramesInWorkspace fills the others from a later one): a frame without a channel or
    offset is still a sensor's hit."""
    got, _, _ = _isolated({(15, 2, 1): {"undecoded": (frame,)}, (0, 4, 0): {"undecoded": (frame,)}})
    assert got == ALL


def test_a_frame_whose_beam_word_did_not_decode_costs_its_revolution_if_it_carried_the_offset():
    """No frame of the block has an offset: the rotor's zero is unknown (processWorkspaceBlock
    discards it)."""
    got, _, _ = _isolated({(1, 2, 0): {"undecoded": (1,)}})
    assert got == ALL - {(1, 2)}


def test_a_sweep_decoded_nowhere_costs_its_revolution():
    got, _, _ = _isolated({(15, 1, 1): {"undecoded": (0, 1, 2, 3)}})
    assert got == ALL - {(15, 1)}


def test_two_offsets_in_a_block_cost_its_revolution():
    """processWorkspaceBlock: an offset on one and only one sensor (the FPGA's fourth frame
    carries one too in 8.5 % of sweeps)."""
    got, _, _ = _isolated({(0, 5, 1): {"offset_at": (1, 3)}})
    assert got == ALL - {(0, 5)}


def _two_sweeps(gap, second_sweeps=False, undecoded_last=False, interleave=False):
    """Two stations (channels 1 and 3) whose sweeps of one revolution share a workspace: station
    3's starting ``gap`` ticks after station 1's last hit; ``second_sweeps``: both are second
    sweeps (else station 1's first meets station 3's second)."""
    rng = np.random.default_rng(11)
    angles = {(ch, r): deck_angles(rng)[0] for ch in (1, 3) for r in range(3)}
    zeros = {(1, r): 10_000 + r * 2 * SLOT for r in range(3)}
    zeros.update({(3, r): 10_000 + (2 * r + 1) * SLOT for r in range(3)})
    sweep1 = 1 if second_sweeps else 0
    offsets1 = fpga.sweep_offsets(angles[1, 1], 1)[:, sweep1]
    offsets3 = fpga.sweep_offsets(angles[3, 1], 3)[:, 1]
    start3 = offsets3.min() if not interleave else offsets3.mean()
    zeros[3, 1] = int(round(zeros[1, 1] + offsets1.max() + gap - start3))
    change = {(1, 1, 1 if second_sweeps else 0): {"undecoded": (3,)}} if undecoded_last else {}
    frame_list, owner = schedule(zeros, angles, change)
    assert _shared(frame_list, owner) == [([(1, 1, sweep1), (3, 1, 1)], interleave)]
    p, out = reported(close_workspace(frame_list), max_n_bs=4)
    got = [(ch, revolution_of(owner, frame_list, t, ch)) for t, ch, _ in out]
    return got, p, out


EVERY = [(1, 0), (3, 0), (1, 1), (3, 1), (1, 2), (3, 2)]


def test_two_sweeps_one_after_the_other_in_a_workspace_make_two_blocks():
    got, p, _ = _two_sweeps(gap=3000)
    assert sorted(got) == sorted(EVERY)
    assert p.groups_used == p.groups == 2 * len(EVERY) - 1  # one workspace of two sweeps


def test_interleaved_sweeps_of_two_stations_cost_both():
    """Mixed into blocks of four frames in arrival order, the two sweeps make blocks with a
    sensor twice or two channels: one bad block rejects the workspace."""
    got, _, _ = _two_sweeps(gap=0, interleave=True)
    assert sorted(got) == sorted(set(EVERY) - {(1, 1), (3, 1)})


def test_a_workspace_reports_only_its_last_pairing():
    """Both stations' second sweeps in one workspace: both pair, handleAngles reports the later
    (its baseStation out-parameter is overwritten), and the earlier's angles wait in the result
    struct, valid, until cleared: the core's usePulseResult never sees them."""
    got, p, out = _two_sweeps(gap=3000, second_sweeps=True)
    assert sorted(got) == sorted(set(EVERY) - {(1, 1)}) and p.pairs == {1: 3, 3: 3}


def test_a_sweeps_last_frame_without_channel_takes_the_next_blocks_channel():
    """2026.08's augmentFramesInWorkspace gives a frame without a channel the channel of the
    nearest later frame that has one, across blocks: station 1's last frame takes station 3's
    channel, its block holds two channels, the workspace is rejected (2021.06 filled only the
    frame right before a decoded one, and would have kept both)."""
    got, _, _ = _two_sweeps(gap=3000, undecoded_last=True)
    assert sorted(got) == sorted(set(EVERY) - {(1, 1), (3, 1)})


def test_three_sweeps_in_one_workspace_overflow_it_and_cost_all_three():
    """Eight slots (two blocks): the ninth frame finds the workspace full, storePulse fails and
    the workspace is cleared without being processed, the ninth dropped; the three frames after
    it make no block."""
    rng = np.random.default_rng(5)
    angles = {(ch, r): deck_angles(rng)[0] for ch in (0, 1, 2) for r in range(3)}
    for ch, d in ((0, 0.0), (1, -0.5), (2, 0.5)):  # their first sweeps far apart
        angles[ch, 1] = 0.2 + np.array([-d / 2, d / 2]) + rng.uniform(-0.004, 0.004, (4, 2))
    zeros = {(ch, r): 20_000 + (3 * r + k) * SLOT for k, ch in enumerate((0, 1, 2))
             for r in range(3)}
    end = zeros[0, 1] + fpga.sweep_offsets(angles[0, 1], 0)[:, 1].max()
    for ch in (1, 2):  # their second sweeps right after station 0's, 2000 ticks apart
        offsets = fpga.sweep_offsets(angles[ch, 1], ch)[:, 1]
        zeros[ch, 1] = int(round(end + 2000 - offsets.min()))
        end = zeros[ch, 1] + offsets.max()
    frame_list, owner = schedule(zeros, angles)
    assert _shared(frame_list, owner) == [([(0, 1, 1), (1, 1, 1), (2, 1, 1)], False)]
    _, out = reported(close_workspace(frame_list), max_n_bs=4)
    got = {(ch, revolution_of(owner, frame_list, t, ch)) for t, ch, _ in out}
    assert got == {(ch, r) for ch in (0, 1, 2) for r in (0, 2)}


def test_a_channel_beyond_max_n_bs_is_ignored_but_fills_the_workspace():
    """CONFIG_DECK_LIGHTHOUSE_MAX_N_BS 4 (the default): channel 15's blocks are not paired
    (handleAngles: channel < CONFIG_DECK_LIGHTHOUSE_MAX_N_BS), yet its frames still take
    workspace slots."""
    got, _, _ = _isolated(max_n_bs=4)
    assert got == {(ch, rev) for ch in (0, 1, 2) for rev in range(6)}
    with pytest.raises(EstimatorInputError, match="max_n_bs 17: CONFIG_DECK_LIGHTHOUSE_MAX_N_BS is 2"):
        pulse_v2.PulseProcessorV2(SYSTEM, LH2_FIRMWARE_2026, max_n_bs=17)
    with pytest.raises(EstimatorInputError, match="'relaxed' .* not firmware 2026.08's"):
        pulse_v2.PulseProcessorV2(SYSTEM, RELAXED)


def test_channel_0s_first_revolution_at_tick_0_pairs_with_the_zeroed_memory():
    """At boot v2.blocks are zero: channel 0, rotor zero at tick 0. A channel-0 block whose
    rotor zero is within 10 ticks of tick 0 pairs with that (isBlockPairGood checks only the
    channel and the zero) and the firmware reports angles of offsets 0: -2 pi / 3."""
    rng = np.random.default_rng(2)
    angles = {(0, r): deck_angles(rng)[0] for r in range(2)}
    frame_list, _ = schedule({(0, 0): 1 << 24, (0, 1): (1 << 24) + SLOT}, angles)
    _, out = reported(close_workspace(frame_list), max_n_bs=4)
    assert len(out) == 3  # the first revolution's sweeps each, then the second as usual
    assert np.allclose(out[0][2][:, 0], -2 * np.pi / 3, atol=1e-6)


# --- the result struct, as the core uses it --------------------------------------------------------

def test_angles_go_stale_after_a_revolution_and_a_repeated_station_clears_the_unseen():
    """clearStaleAnglesAfterTimeout: a station whose angles were not calculated again within its
    revolution period (in us) is cleared at the next frame; pulseProcessorClearOutdated: a
    station used again before the others were clears those not seen since."""
    _, p, _ = _isolated(channels=(0, 1), revolutions=3, max_n_bs=4)
    # the closing frame, five slots later: station 0 stale, station 1 calculated at that frame
    assert _stations(p.result.valid[V2]) == [0, 2, 0, 0]
    rng = np.random.default_rng(1)
    zeros, angles = one_at_a_time((0, 1), 3, 50_000, rng)
    frame_list, _ = schedule(zeros, angles)
    p = pulse_v2.PulseProcessorV2(SYSTEM, LH2_FIRMWARE_2026)
    seen = []
    p.on_angles = lambda ch, t_us, raw: seen.append((ch, _stations(p.result.valid[V2])))
    for f in frame_list:
        p.feed(f)
    assert [s[1][s[0]] for s in seen] == [2] * len(seen)
    assert all(v[1 - ch] == 0 for ch, v in seen)  # SLOT apart: the other went stale meanwhile
    p.result.valid[:, :3] = 2
    received = np.zeros(4, bool)  # the core's receivedBsSweep
    for bs in (0, 1):
        pulse_v2.clear_outdated(received, p.result, bs)
    assert _stations(p.result.valid[V2]) == _stations(p.result.valid[V1]) == [2, 2, 2, 0]
    pulse_v2.clear_outdated(received, p.result, 0)  # station 0 again: 2 was not seen since, it goes
    assert _stations(p.result.valid[V2]) == _stations(p.result.valid[V1]) == [2, 2, 0, 0]
    assert received.tolist() == [True, False, False, False]


def test_a_calculation_in_the_future_is_stale_too():
    """clearStaleAnglesAfterTimeout takes the difference unsigned (uint64_t elapsed_us)."""
    result = pulse_v2.PulseResult(2)
    result.set_lh2(1, np.zeros((4, 2), np.float32), now_us=5000)
    result.clear_stale(5000)
    assert _stations(result.valid[V2]) == [0, 2]
    result.clear_stale(4999)
    assert _stations(result.valid[V2]) == [0, 0]


def _stations(valid: np.ndarray) -> list[int]:
    """Per station its sensors' valid count (the v2 processor writes all four together)."""
    assert (valid == valid[:, :1]).all()
    return valid[:, 0].tolist()


def test_the_result_is_calibrated_and_converted_as_the_core_does():
    """pulseProcessorApplyCalibration (lighthouseCalibrationApplyV2; no calibration: the raw
    angles copied) and convertV2AnglesToV1Angles (pulseProcessorV2ConvertToV1Angles) for every
    station with both sweeps."""
    result = pulse_v2.PulseResult(4)
    raw = np.array([[0.1, 0.3], [0.11, 0.31], [0.12, 0.29], [0.13, 0.30]], np.float32)
    result.set_lh2(1, raw, 0)
    result.angles[V2, 2] = raw + 0.01
    calib = SYSTEM.calibrations[SYSTEM.stations[0]]
    assert result.apply_calibration(1, calib)
    assert result.corrected[V2, 1].tobytes() == calibration.correct(
        raw, np.broadcast_to(calib, (4, 2, 7)), LH2).tobytes()
    assert not result.apply_calibration(2, None)
    assert result.corrected[V2, 2].tobytes() == result.angles[V2, 2].tobytes()
    result.valid[V1, 3] = 2
    result.convert_v2_to_v1()
    assert _stations(result.valid[V1]) == [0, 2, 0, 0]
    assert result.corrected[V1, 1].tobytes() == \
        calibration.lh2_to_lh1(result.corrected[V2, 1]).tobytes()
    result.processed(1)
    assert _stations(result.valid[V2]) == _stations(result.valid[V1]) == [0, 0, 0, 0]


def test_lh2_processor_runs_the_builds_own():
    assert isinstance(pulse_v2.lh2_processor(SYSTEM, LH2_FIRMWARE_2026), pulse_v2.PulseProcessorV2)
    assert isinstance(pulse_v2.lh2_processor(SYSTEM, LH2_FIRMWARE, max_n_bs=16),
                      frames.PulseProcessor)


# --- calibration over the air (the slow bits) --------------------------------------------------

HALF = st.floats(-1.0, 1.0, width=16)


@settings(max_examples=40, deadline=None)
@given(st.lists(HALF, min_size=14, max_size=14), st.integers(0, 2 ** 32 - 1))
def test_an_info_block_goes_through_the_ootx_bit_stream(values, uid):
    cal = Calibration((SweepCalibration(*values[:7]), SweepCalibration(*values[7:])), uid, True)
    d = ootx.OotxDecoder()
    stream = ootx.bits(ootx.info_block(cal))
    assert [d.process_bit(b) for b in stream] == [False] * (len(stream) - 1) + [True]
    assert d.calibration() == cal


def test_an_ootx_frame_with_a_wrong_crc_is_not_decoded():
    """2026.08's ootx_decoder.c checks the CRC-32 (2021's did not)."""
    cal = Calibration((SweepCalibration(0.5), SweepCalibration(-0.25)), 7, True)
    stream = ootx.bits(ootx.info_block(cal))
    stream[18 + 17 * 3 + 5] ^= 1  # a bit of the block's second word
    d = ootx.OotxDecoder()
    assert not any(d.process_bit(b) for b in stream) and not d.is_fully_decoded
    assert zlib.crc32(d.frame()) != d.crc32


def test_a_station_sends_its_calibration_one_bit_a_revolution():
    """handleCalibrationData: a decoded frame with an offset whose rotor zero is a new
    revolution's (more than 80 % of the shortest one after the last) hands the slow bit to its
    channel's decoder; the second sweep's offset frame, same rotor zero, does not; the frame
    completing the block reports calibDataIsDecoded."""
    cal = Calibration((SweepCalibration(0.0123, -0.004), SweepCalibration(0.002, 0.003)), 99, True)
    stream = ootx.bits(ootx.info_block(cal))
    rng = np.random.default_rng(4)
    n = len(stream)
    zeros = {(3, r): 2_000_000 + r * CYCLE_PERIODS[3] for r in range(n + 1)}  # (ootxTimestamps
    # start at 0: a first rotor zero within 80 % of a revolution of tick 0 would carry no bit)
    angles = {key: deck_angles(rng)[0] for key in zeros}
    change = {(3, r, s): {"slow_bit": stream[r] if r < n else 0} for r in range(n + 1) for s in (0, 1)}
    frame_list, owner = schedule(zeros, angles, change)
    p = pulse_v2.PulseProcessorV2(SYSTEM, LH2_FIRMWARE_2026)
    decoded_at = []
    for f in frame_list:
        p.feed(f)
        if p.calibration_decoded:
            decoded_at.append(owner[id(f)])
    assert decoded_at == [(3, n - 1, 0)] and p.decoders[3].calibration() == \
        ootx.calibration_of(ootx.info_block(cal))
