"""LH2 crossing-beam estimates from the deck's raw FPGA frames (``lhUartFrame`` events).

The frames are what the Lighthouse deck's FPGA reports per sensor hit, before
the firmware's pulse processor: the sensor, the base-station channel where the
beam word decoded, the beam-word offset (where the rotor was, 24 MHz ticks
since its zero), and the FPGA timestamp (24 bits, 24 MHz). Two pulse
processors turn them into sweep angles, which then go through the same
calibration and crossing beam as the onboard estimates:

``firmware``: the dataset's (2021) firmware, rule for rule
(``pulse_processor_v2.c``, ``lighthouse_core.c``): frames are grouped while
their timestamps are within 10000 ticks, at most 8; a group is used only if
it holds 4 or 8 frames and every block of 4 has all four sensors, one decoded
channel and exactly one frame with an offset (one bad block rejects the
group); sweeps are first or second by arrival order, paired by rotor start
time within 10 ticks; a station's angles go stale after one rotor period;
crossing beam runs when station 1 completes, needs station 0 fresh, and
consumes both.

``relaxed``: the same frames read less conservatively, with the same
crossing-beam trigger: several offsets that agree on the rotor's start time
(within 40 ticks) make one block where the firmware drops the whole group (its
main loss), a bad block is dropped alone, a group's frames are sorted into
blocks by channel (two stations' overlapping sweeps interleave), a frame
whose channel did not decode joins the channel whose frames are nearest, the
sweep is told from the offsets (the first sweep sits near a third of the
period, the second near two thirds) rather than from arrival order, a
block whose sensors moved relative to each other by more than motion can (a
frame of the other station taken in) is dropped, and a sweep whose beam word
decoded at no sensor (no channel, no offset) is placed by its station's rotor: the
channel whose last decoded revolution, projected at its measured period, puts the sensors
where that sweep last had them, counted from the rotor zero of the same revolution's other
sweep when that one decoded. What was tried and left out, and why: ``docs/decisions.md``.

``three-sensor``: ``relaxed`` with blocks of three sensors too (the FPGA loses
one of two hits that come close together): a position from one of the deck's
two diagonals, whose midpoint is the centre the four sensors' mean gives.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from . import crossing_beam
from .calibration import correct
from .constants import N_SENSORS
from .motion import motion_shift
from .registry import PulseProcessorSpec
from .series import CROSSING_BEAM, EstimateSeries, FrameCounts, angle_times
from .system import LighthouseSystem

MASK = (1 << 24) - 1  # the FPGA timestamps' width
TICKS_PER_US = 24
TICKS_PER_S = TICKS_PER_US * 1_000_000
CYCLE_PERIODS = tuple(p // 2 for p in (  # pulse_processor_v2.c: per channel, 24 MHz ticks
    959000, 957000, 953000, 949000, 947000, 943000, 941000, 939000,
    937000, 929000, 919000, 911000, 907000, 901000, 893000, 887000))
MAX_TICKS_SENSOR_TO_SENSOR = 10000
MAX_TICKS_BETWEEN_SWEEP_STARTS = 10
WORKSPACE_SLOTS = 8  # two blocks of four sensors
FIRMWARE_STATIONS = 2  # the 2021 pulse processor handles channels 0 and 1 only
NO_CHANNEL = 2
"""What the dataset's firmware logs as ``basestation`` when the beam word did not decode (its
first frame of a group, mostly): the value past its two channels."""
RELAXED_AGREE_TICKS = 40  # offsets of one block agreeing on the rotor start this closely
JOIN_TICKS = 1200  # a frame without a channel joins a channel's frames this close in time
SHAPE_TICKS = 150  # a block's sensors keep their relative offsets this closely between revolutions
SHAPE_MEMORY_US = 100_000  # ... compared with the same sweep of the same station this recent
TRACK_MEMORY_US = 100_000  # a channel's rotor phase is projected over at most this long
TRACK_TICKS = 1500  # ... and must put a sweep this close to where that sweep last was
PERIOD_DRIFT_TICKS = 20  # a rotor period measured this far from nominal is a misdecode
PERIOD_GAIN = 0.05  # the period estimate's smoothing, one revolution's measurement at a time
DIAGONAL_MEMORY_MS = 500.0  # a diagonal's difference from the four-sensor mean, kept this long


def _diff(a: int, b: int) -> int:
    return (a - b) & MASK


def _abs_diff_larger(a: int, b: int, limit: int) -> bool:
    return _diff(a + limit, b) > 2 * limit


@dataclass
class Frame:
    sensor: int
    channel: int | None
    offset: int  # 0: none
    ts: int
    t_us: int
    width: int = 0  # the pulse's length in ticks: what tells an LH1 flash from a sweep
    slow_bit: int = 0  # LH2: the OOTX bit its beam word carried (firmware 2026.08 reads it)


@dataclass(slots=True)
class _Block:
    channel: int
    offsets: list  # per sensor, ticks since the rotor's zero
    ts0: int  # when the rotor was at zero
    second: bool | None = None  # relaxed: which sweep, from the offsets
    tracked: bool = False  # relaxed: ts0 predicted from the channel's rotor, no offset decoded


def frames_of(log: UsdLog) -> list[Frame]:
    if "lhUartFrame" not in log:
        raise EstimatorInputError("the log has no lhUartFrame events (the deck's raw frames): "
                                  "record with them in config.txt to replay from frames")
    e = log["lhUartFrame"]
    channel = e["basestation"].astype(int)
    return [Frame(int(s), (int(c) if c < NO_CHANNEL else None), int(o), int(ts) & MASK, int(t))
            for s, c, o, ts, t in zip(e["sensor"], channel, e["offset"], e["timestampFPGA"],
                                      e.timestamp_raw)]


def _firmware_block(slots: list[Frame]) -> _Block | None:
    """processWorkspaceBlock: four frames of four sensors, one channel, exactly one offset."""
    if {f.sensor for f in slots} != set(range(N_SENSORS)):
        return None
    channels = {f.channel for f in slots if f.channel is not None}
    if len(channels) != 1:
        return None
    with_offset = [f for f in slots if f.offset]
    if len(with_offset) != 1:
        return None
    base = with_offset[0]
    offsets = [0] * N_SENSORS
    for f in slots:
        offsets[f.sensor] = f.offset if f is base else _diff(base.offset, _diff(base.ts, f.ts))
    return _Block(channels.pop(), offsets, _diff(base.ts, base.offset))


def _by_channel(slots: list[Frame], min_sensors: int) -> tuple[list[list[Frame]], list[Frame]]:
    """A group's blocks, one per channel: two stations' sweeps may overlap in one group, their
    frames interleaved. A frame whose channel did not decode joins the channel, lacking its
    sensor, whose decoded frames it is nearest in time (within JOIN_TICKS: one sweep crosses
    the deck in about 700 ticks); otherwise it is dropped. Blocks of ``min_sensors`` or more
    are kept (three: the FPGA drops a hit due within microseconds of another's, and a
    position needs only one of the deck's two diagonals, see :func:`_three_sensor_position`).
    Also returned: the frames without a channel that joined none (a sweep whose beam word
    decoded at no sensor), for :meth:`PulseProcessor._tracked_block`."""
    by_channel: dict[int, list[Frame]] = {}
    unplaced = []
    for f in slots:
        if f.channel is not None:
            by_channel.setdefault(f.channel, []).append(f)
    anchors = {ch: [g.ts for g in fs] for ch, fs in by_channel.items()}
    for f in slots:
        if f.channel is None:
            near = [(min(min(_diff(f.ts, t), _diff(t, f.ts)) for t in anchors[ch]), ch)
                    for ch, fs in by_channel.items() if all(g.sensor != f.sensor for g in fs)]
            near = [(d, ch) for d, ch in near if d <= JOIN_TICKS]
            if near:
                ch = min(near)[1]
                by_channel[ch].append(Frame(f.sensor, ch, f.offset, f.ts, f.t_us))
            else:
                unplaced.append(f)
    blocks = [fs for fs in by_channel.values()
              if len(fs) >= min_sensors and len({g.sensor for g in fs}) == len(fs)]
    return sorted(blocks, key=lambda fs: min(g.t_us for g in fs)), unplaced


def _sweep_tick(block: _Block) -> int:
    """When the sweep crossed the deck: its rotor zero plus its sensors' mean offset (plain
    Python: the mock's deck runs this per sweep pair)."""
    seen = block.offsets
    total = sum(seen)
    if total != total:  # a three-sensor block's missing one is NaN
        seen = [o for o in seen if o == o]
        total = sum(seen)
    return (block.ts0 + int(round(total / len(seen)))) & MASK


def _rezero(block: _Block, ts0: int) -> _Block:
    """The block's offsets counted from another rotor zero a few ticks away."""
    shift = ((block.ts0 - ts0 + MASK // 2) & MASK) - MASK // 2
    return _Block(block.channel, [o + shift for o in block.offsets], ts0, block.second)


_TWO_PI = np.float32(2 * np.pi)  # 2 * M_PI_F: the same float32
_PI = np.float32(np.pi)  # M_PI_F
_SWEEP_SHIFT = np.array([np.pi / 3, -np.pi / 3], np.float32)  # +-(M_PI_F / 3.0f), the same float32s


def calculate_angles(first_offsets, second_offsets, channel: int) -> np.ndarray:
    """``calculateAngles`` (pulse_processor_v2.c, both builds): a revolution's two blocks'
    offsets (ticks since the rotor's zero, per sensor; NaN where a relaxed block lacks one)
    into raw sweep angles ``(sensor, sweep)``, float32 in the firmware's order of operations:
    ``offset * 2 * M_PI_F / period - M_PI_F +- M_PI_F / 3.0f``."""
    offsets = np.array((first_offsets, second_offsets), np.float32).T
    return offsets * _TWO_PI / np.float32(CYCLE_PERIODS[channel]) - _PI + _SWEEP_SHIFT


def _augment(slots: list[Frame]) -> list[Frame]:
    """augmentFramesInWorkspace: a frame without a channel takes that of a later frame."""
    out, channel = [], None
    for f in reversed(slots):
        if f.channel is not None:
            channel = f.channel
        out.append(f if f.channel is not None or channel is None else
                   Frame(f.sensor, channel, f.offset, f.ts, f.t_us))
    return out[::-1]


@dataclass(frozen=True)
class Trigger:
    """A crossing-beam trigger: when (``t_us``), of which ``stations``, and what it read: each
    station's revolution's two blocks' ``offsets`` and the two blocks themselves. Its raw angles
    and sweep times are reckoned when read (:func:`raw_angles`, :func:`sweep_times`: over many
    triggers at once, as the offline replay reads them); unpacked, ``(t_us, stations, raw
    (sensor, station, sweep), sweep_s (station, sweep))``."""

    t_us: int
    stations: tuple[int, int]
    offsets: tuple
    blocks: tuple

    def __iter__(self):
        return iter((self.t_us, self.stations, raw_angles([self])[0], sweep_times([self])[0]))


def raw_angles(triggers) -> np.ndarray:
    """The triggers' raw sweep angles ``(n, sensor, station, sweep)``: :func:`calculate_angles`
    on every station's offsets at once (the same float32 operations, element by element)."""
    offsets = np.array([t.offsets for t in triggers], np.float32)  # (n, station, sweep, sensor)
    periods = np.array([CYCLE_PERIODS[c] for c in triggers[0].stations], np.float32)
    angles = offsets * _TWO_PI / periods[None, :, None, None] - _PI + _SWEEP_SHIFT[:, None]
    return angles.transpose(0, 3, 1, 2)


def sweep_times(triggers) -> np.ndarray:
    """Each trigger's sweeps' times ``(n, station, sweep)``, s from the trigger's (the second
    sweep of its last station), negative: when each crossed the deck (:func:`_sweep_tick`)."""
    ticks = np.array([[[_sweep_tick(b) for b in t.blocks[k]] for k in range(len(t.blocks))]
                      for t in triggers], np.int64)
    return -((ticks[:, -1:, 1:] - ticks) & MASK) / TICKS_PER_S


class PulseProcessor:
    """The pulse processor and the crossing-beam trigger, frame by frame: ``feed`` a frame,
    read the triggered estimates' raw angles and sweep times from ``out``; the mock's
    Lighthouse deck runs one on the frames it simulates. ``spec`` (an LH2 entry of
    :mod:`.registry`) says whose rules: the firmware's, or the relaxed ones and with how few
    sensors."""

    def __init__(self, system: LighthouseSystem, spec: PulseProcessorSpec, on_angles=None):
        self.on_angles = on_angles  # on_angles(channel, t_us, raw (sensor, sweep)): a station done
        self.system = system
        self.spec = spec
        self.relaxed = spec.relaxed
        self.min_sensors = spec.min_sensors
        self.n_channels = len(CYCLE_PERIODS) if self.relaxed else FIRMWARE_STATIONS
        self.slots: list[Frame] = []
        self.latest_ts = 0
        self.previous: dict[int, _Block] = {}  # per channel, the block waiting for its partner
        self.angles: dict[int, tuple[list, list]] = {}  # per channel, its revolution's two blocks' offsets
        # (first, second): their raw angles (calculate_angles) reckoned only when read
        self.angles_us: dict[int, int] = {}
        self.received: set[int] = set()  # pulseProcessorClearOutdated's stations of this cycle
        self.groups = self.groups_used = 0
        self.pairs: dict[int, int] = {}
        self.shapes: dict = {}  # relaxed: per (channel, sweep), the last block's sensor offsets
        self.rotor: dict = {}  # relaxed: per channel, (t_us, ts0, period) of the last decoded sweep
        self.pair_blocks: dict[int, tuple[_Block, _Block]] = {}  # per channel, its latest pair
        self.out: list[Trigger] = []  # the crossing-beam triggers, in order

    def feed(self, f: Frame) -> None:
        self._clear_stale(f.t_us)
        if _abs_diff_larger(f.ts, self.latest_ts, MAX_TICKS_SENSOR_TO_SENSOR):
            blocks = self._group_blocks(self.slots)
            self.slots = []
            for block in blocks:
                self._use_block(block, f.t_us)
        self.latest_ts = f.ts
        if len(self.slots) < WORKSPACE_SLOTS:
            self.slots.append(f)
        else:
            self.slots = []

    def _clear_stale(self, t_us: int) -> None:
        for ch in list(self.angles):
            if t_us - self.angles_us[ch] > CYCLE_PERIODS[ch] // TICKS_PER_US:
                del self.angles[ch]

    # grouping: the workspace's frames into blocks of four sensors
    def _group_blocks(self, slots: list[Frame]) -> list[_Block]:
        if not slots:
            return []
        self.groups += 1
        if self.relaxed:
            by_channel, unplaced = _by_channel(slots, self.min_sensors)
            blocks = [b for b in map(self._relaxed_block, by_channel) if b]
            if len({f.sensor for f in unplaced}) == len(unplaced) >= self.min_sensors:
                tracked = self._tracked_block(unplaced)
                if tracked is not None:
                    blocks.append(tracked)
        else:
            slots = _augment(slots)
            if len(slots) < N_SENSORS or len(slots) % N_SENSORS:
                return []
            found = [_firmware_block(slots[k:k + N_SENSORS]) for k in range(0, len(slots), N_SENSORS)]
            if any(b is None for b in found):
                return []  # one bad block rejects the whole workspace
            blocks = [b for b in found if b is not None]
        if blocks:
            self.groups_used += 1
        return blocks

    def _relaxed_block(self, slots: list[Frame]) -> _Block | None:
        starts = [_diff(f.ts, f.offset) for f in slots if f.offset]
        if not starts or any(_abs_diff_larger(t, starts[0], RELAXED_AGREE_TICKS) for t in starts):
            return None  # no rotor phase, or offsets that disagree (a misdecoded beam word)
        channel, ts0 = slots[0].channel, starts[0]
        if channel is None or channel >= len(CYCLE_PERIODS):
            return None
        period = CYCLE_PERIODS[channel]
        offsets = np.full(N_SENSORS, np.nan)
        for f in slots:
            offsets[f.sensor] = _diff(f.ts, ts0) % period
        second = bool(np.nanmean(offsets) > period / 2)
        if not self._keeps_shape((channel, second), offsets, slots[0].t_us):
            return None
        self._track_rotor(channel, ts0, slots[0].t_us)
        return _Block(channel, list(offsets), ts0, second)

    # rotor tracking: a sweep whose beam word decoded nowhere, placed by its channel's rotor phase
    def _track_rotor(self, channel: int, ts0: int, t_us: int) -> None:
        """Keep each channel's last rotor zero and its period in FPGA ticks (the station's
        clock and the deck's differ by a few ppm: 2-3 ticks a revolution)."""
        nominal = CYCLE_PERIODS[channel]
        last = self.rotor.get(channel)
        period = nominal if last is None else last[2]
        if last is not None and t_us - last[0] <= TRACK_MEMORY_US:
            revolutions = round(_diff(ts0, last[1]) / period)
            if revolutions >= 1:
                measured = _diff(ts0, last[1]) / revolutions
                if abs(measured - nominal) <= PERIOD_DRIFT_TICKS:
                    period += PERIOD_GAIN * (measured - period)
        self.rotor[channel] = (t_us, ts0, period)

    def _tracked_block(self, frames: list[Frame]) -> _Block | None:
        """A block of frames no beam word decoded in: its channel is the one whose rotor,
        projected from the last decoded revolution, puts these sensors where the same sweep of
        that channel last had them (the deck moves the sweep's offsets by tens of ticks a
        revolution, the two stations' sweeps are thousands apart); one such channel or none."""
        t_us = frames[0].t_us
        found = []
        for channel, (seen_us, last_ts0, period) in self.rotor.items():
            if t_us - seen_us > TRACK_MEMORY_US:
                continue
            ts0 = (last_ts0 + round(_diff(frames[0].ts, last_ts0) // period * period)) & MASK
            offsets = np.full(N_SENSORS, np.nan)
            for f in frames:
                offsets[f.sensor] = _diff(f.ts, ts0) % period
            second = bool(np.nanmean(offsets) > period / 2)
            shape = self.shapes.get((channel, second))
            if shape is None or t_us - shape[0] > SHAPE_MEMORY_US:
                continue
            a, b = offsets, shape[1]
            if abs(np.nanmean(a) - np.nanmean(b)) > TRACK_TICKS or \
                    np.nanmax(np.abs((a - np.nanmean(a)) - (b - np.nanmean(b)))) > SHAPE_TICKS:
                continue
            found.append(_Block(channel, list(offsets), ts0, second, tracked=True))
        return found[0] if len(found) == 1 else None

    def _keeps_shape(self, key, offsets: np.ndarray, t_us: int) -> bool:
        """Whether a block's sensors sit where the same sweep of the same station last put them,
        relative to each other: a frame of another station's overlapping sweep taken into the
        block breaks that shape by hundreds of ticks, while motion moves it by tens."""
        last = self.shapes.get(key)
        if last is not None and t_us - last[0] <= SHAPE_MEMORY_US:
            common = np.isfinite(offsets) & np.isfinite(last[1])
            a, b = offsets[common], last[1][common]
            if np.abs((a - a.mean()) - (b - b.mean())).max() > SHAPE_TICKS:
                return False
        if np.isfinite(offsets).all() or last is None:
            self.shapes[key] = (t_us, offsets)
        return True

    # pairing: a first and a second sweep of one revolution make a station's angles
    def _use_block(self, block: _Block, t_us: int) -> None:
        ch = block.channel
        if ch >= self.n_channels:
            return
        if self.relaxed:
            if not block.second:
                self.previous[ch] = block
                return
            first = self.previous.pop(ch, None)
            if first is None or _abs_diff_larger(block.ts0, first.ts0, RELAXED_AGREE_TICKS):
                return
            if first.tracked != block.tracked:  # one sweep decoded: its rotor zero holds for both
                first, block = (_rezero(b, first.ts0 if block.tracked else block.ts0)
                                for b in (first, block))
        else:
            first = self.previous.get(ch)
            if first is None or first.channel != ch or \
                    _abs_diff_larger(block.ts0, first.ts0, MAX_TICKS_BETWEEN_SWEEP_STARTS):
                self.previous[ch] = block
                return
        self.angles[ch] = (first.offsets, block.offsets)
        self.angles_us[ch] = t_us
        self.pair_blocks[ch] = (first, block)
        self.pairs[ch] = self.pairs.get(ch, 0) + 1
        if self.on_angles is not None:
            self.on_angles(ch, t_us, calculate_angles(*self.angles[ch], ch))
        self._second_sweep(ch, t_us)

    def _second_sweep(self, ch: int, t_us: int) -> None:
        """usePulseResult on a completed station: the crossing beam's trigger."""
        if not self.system.valid[ch]:
            return  # no geometry and calibration: the firmware does not estimate with it
        # pulseProcessorClearOutdated: a station seen twice in a cycle clears the unseen ones
        if ch in self.received:
            for other in range(FIRMWARE_STATIONS):
                if other not in self.received:
                    self.angles.pop(other, None)
            self.received.clear()
        self.received.add(ch)
        if ch == 1:
            if 0 in self.angles and 1 in self.angles:
                self.out.append(Trigger(t_us, (0, 1), (self.angles[0], self.angles[1]),
                                        (self.pair_blocks[0], self.pair_blocks[1])))
            self.angles.pop(0, None)  # pulseProcessorProcessed: both consumed
            self.angles.pop(1, None)


def replay_frames(log: UsdLog, system: LighthouseSystem, processor: PulseProcessorSpec,
                  dtype=np.float32, compensate_motion: bool = False) -> EstimateSeries:
    """Crossing-beam estimates from the log's raw frames through ``processor``, with ``frames``
    saying how they fared; ``compensate_motion``: each moved back by the shift the deck's
    motion between its sweeps gave it (:mod:`.motion`: offline, it needs the next estimate)."""
    if system.system_type not in processor.system_types:
        systems = "/".join(f"LH{t}" for t in processor.system_types)
        raise EstimatorInputError(f"estimates from frames are for {systems} (beam-word offsets); "
                                  f"the config is LH{system.system_type}")
    p = fed_log(log, system, processor)
    estimates = estimate_triggered(p.out, system, processor, dtype, compensate_motion)
    return replace(estimates, angle_t_ms=angle_times(log),
                   frames=FrameCounts(processor, len(log["lhUartFrame"]), p.groups, p.groups_used,
                                      dict(p.pairs)))


def fed(frames: list[Frame], system: LighthouseSystem, processor: PulseProcessorSpec) -> PulseProcessor:
    """``processor`` after every frame; its ``out`` holds what it triggered."""
    p = PulseProcessor(system, processor)
    for f in frames:
        p.feed(f)  # the last workspace is never processed: no frame came after it onboard either
    return p


def fed_log(log: UsdLog, system: LighthouseSystem, processor: PulseProcessorSpec) -> PulseProcessor:
    """:func:`fed` with every frame of ``log``. Under the firmware's rules the frames are grouped
    and the blocks checked on whole arrays (:func:`_firmware_workspaces`), and the blocks go to
    the same pairing and trigger (``_use_block``): the state :func:`fed` leaves, in a fraction
    of the time. Frame by frame for the relaxed rules, and for a log whose times go back (the
    staleness of a station's angles is then a per-frame matter)."""
    if "lhUartFrame" not in log:
        frames_of(log)  # its error
    e = log["lhUartFrame"]
    t_us = e.timestamp_raw.astype(np.int64)
    if processor.relaxed or np.any(np.diff(t_us) < 0):
        return fed(frames_of(log), system, processor)
    p = PulseProcessor(system, processor)
    channel = e["basestation"].astype(np.int64)
    channel[channel >= NO_CHANNEL] = -1
    p.groups, p.groups_used, used = _firmware_workspaces(
        e["sensor"].astype(np.int64), channel, e["offset"].astype(np.int64),
        e["timestampFPGA"].astype(np.int64) & MASK, t_us)
    for t, blocks in used:
        p._clear_stale(t)  # what every frame up to t cleared: the times only go forward
        for block in blocks:
            p._use_block(block, t)
    return p


def _firmware_workspaces(sensor: np.ndarray, channel: np.ndarray, offset: np.ndarray,
                         ts: np.ndarray, t_us: np.ndarray) -> tuple[int, int, list]:
    """The firmware's workspaces of whole arrays of frames (``channel`` -1: not decoded), as
    ``feed`` and ``_group_blocks`` make them: how many were processed, how many gave blocks,
    and for each of those the time of the frame that closed it and its blocks, in order.

    A workspace ends at a frame more than MAX_TICKS_SENSOR_TO_SENSOR from the one before (the
    first frame is compared with 0, where ``latest_ts`` starts); a ninth frame empties it, so
    a run of n frames leaves its last n % 9; the last run is never processed."""
    n = len(ts)
    if not n:
        return 0, 0, []
    previous = np.concatenate([[0], ts[:-1]])
    starts = np.flatnonzero(((ts + MAX_TICKS_SENSOR_TO_SENSOR - previous) & MASK)
                            > 2 * MAX_TICKS_SENSOR_TO_SENSOR)
    if not len(starts) or starts[0] != 0:
        starts = np.concatenate([[0], starts])
    ends = starts[1:]  # each processed run ends where the next one starts
    kept = (ends - starts[:-1]) % (WORKSPACE_SLOTS + 1)
    used = []
    for size in (N_SENSORS, 2 * N_SENSORS):  # the firmware uses a workspace of one or two blocks
        rows = np.flatnonzero(kept == size)
        idx = ends[rows, None] - size + np.arange(size)  # (workspace, slot): frame indices
        ch = channel[idx]
        for k in range(size - 2, -1, -1):  # augmentFramesInWorkspace: from a later frame
            ch[:, k] = np.where(ch[:, k] >= 0, ch[:, k], ch[:, k + 1])
        per = size // N_SENSORS
        blocks, ch = idx.reshape(-1, N_SENSORS), ch.reshape(-1, N_SENSORS)
        s, has, decoded = sensor[blocks], offset[blocks] != 0, ch >= 0
        lo = np.where(decoded, ch, NO_CHANNEL).min(axis=1)
        hi = np.where(decoded, ch, -1).max(axis=1)
        # processWorkspaceBlock: four sensors, one decoded channel, exactly one offset
        good = ((s < N_SENSORS).all(axis=1) & (lo == hi) & (has.sum(axis=1) == 1)
                & (np.bitwise_or.reduce(1 << s.clip(0, N_SENSORS), axis=1) == (1 << N_SENSORS) - 1))
        good = np.repeat(good.reshape(-1, per).all(axis=1), per)  # one bad block rejects all
        blocks, has, lo = blocks[good], has[good], lo[good]
        base = blocks[np.arange(len(blocks)), has.argmax(axis=1)]
        spread = (offset[base][:, None] - ((ts[base][:, None] - ts[blocks]) & MASK)) & MASK
        offsets = np.empty_like(blocks)
        offsets[np.arange(len(blocks))[:, None], sensor[blocks]] = \
            np.where(blocks == base[:, None], offset[blocks], spread)
        made = [_Block(c, o, z) for c, o, z in
                zip(lo.tolist(), offsets.tolist(), ((ts[base] - offset[base]) & MASK).tolist())]
        for j, row in enumerate(rows[good[::per]]):
            used.append((int(row), int(t_us[ends[row]]), made[j * per:(j + 1) * per]))
    used.sort(key=lambda u: u[0])
    return int(np.count_nonzero(kept)), len(used), [(t, blocks) for _, t, blocks in used]


def estimate_triggered(out, system: LighthouseSystem, processor: PulseProcessorSpec,
                       dtype=np.float32, compensate_motion: bool = False) -> EstimateSeries:
    """Calibrate and cross the rays of triggered estimates (a processor's ``out``), all at once;
    a processor taking three-sensor blocks may use a diagonal, corrected by the last
    four-sensor estimate among them; ``compensate_motion``: see :func:`replay_frames`."""
    if not out:
        return EstimateSeries(CROSSING_BEAM, np.zeros(0), np.zeros((0, 3), dtype),
                              np.zeros(0, dtype))
    t = np.array([o.t_us for o in out], np.float64) / 1000.0
    raw = raw_angles(out)  # (n, sensor, 2 stations, 2 sweeps)
    corrected = np.full_like(raw, np.nan)
    for k in range(2):
        there = np.isfinite(raw[:, :, k]).all(axis=-1)  # a sensor a three-sensor block lacks
        calib = np.broadcast_to(system.calibrations[k], (int(there.sum()),) + system.calibrations.shape[1:])
        corrected[:, :, k][there] = correct(raw[:, :, k][there], calib, system.system_type, dtype)
    if processor.diagonals:
        position, delta, ok = _three_sensor_position(corrected, system, dtype, t)
    else:
        position, delta, ok = crossing_beam.estimate(corrected, system, (0, 1), dtype)
    position = position[ok]
    if compensate_motion:
        sweep_s = sweep_times(out)[ok]
        shift = motion_shift(position, t[ok] / 1000, sweep_s, system, (0, 1))
        position = (position - np.nan_to_num(shift)).astype(dtype)
    return EstimateSeries(CROSSING_BEAM, t[ok], position, delta[ok])


DIAGONALS = ((0, 3), (1, 2))
"""The deck's sensors sit at the corners of a rectangle centred on the body: the midpoint of
either diagonal is the centre, which the mean of all four gives when all four are there."""


def _three_sensor_position(corrected: np.ndarray, system: LighthouseSystem, dtype, t_ms: np.ndarray):
    """The crossing beam of all four sensors where they are there, else of one diagonal.

    A diagonal's midpoint differs from the four sensors' mean by each sensor's own
    calibration error, a few tenths of a millimetre that change with the pose: the last
    four-sensor estimate's difference (within DIAGONAL_MEMORY_MS) is added back."""
    mid, dist, ok, _, _ = crossing_beam.crossing_points(corrected, system, (0, 1), dtype)
    ok &= np.isfinite(dist)
    position, delta, _ = crossing_beam.estimate(corrected, system, (0, 1), dtype)
    full = ok.all(axis=1) & np.isfinite(position[:, 0])
    rows = np.arange(len(t_ms))
    last_full = np.maximum.accumulate(np.where(full, rows, -1))
    for a, b in DIAGONALS:
        midpoint = (mid[:, a] + mid[:, b]) / dtype(2)
        use = ~full & ok[:, a] & ok[:, b] & ~np.isfinite(position[:, 0])
        ref = last_full[use]
        known = (ref >= 0) & (t_ms[use] - t_ms[np.maximum(ref, 0)] <= DIAGONAL_MEMORY_MS)
        use_rows = rows[use][known]
        ref = ref[known]
        position[use_rows] = midpoint[use_rows] + (position[ref] - midpoint[ref])
        delta[use_rows] = (dist[use_rows, a] + dist[use_rows, b]) / dtype(2)
    return position, delta, np.isfinite(position[:, 0])

