"""Firmware 2026.08's LH2 pulse processor, rule for rule: the deck's FPGA frames into each
station's sweep angles, for any of the 16 channels.

Ported from ``src/utils/src/lighthouse/pulse_processor_v2.c`` (``pulseProcessorV2ProcessPulse``:
``handleCalibrationData``, then ``handleAngles``) and the parts of ``pulse_processor.c`` the core
calls on its result (:class:`PulseResult`). What 2026.08 changed from the dataset's build
(``git diff 2021.06 2026.08 -- src/utils/src/lighthouse/``), against the 2021 port
(:class:`lhlink.estimate.frames.PulseProcessor`):

- every channel below ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS`` (Kconfig: default 4, range 2-16) is
  paired, kept fresh and read for calibration bits, where 2021 took channels 0 and 1;
- ``augmentFramesInWorkspace`` gives a frame without a channel that of the nearest later frame
  that has one (2021.06 only the frame right before one; the change is 2022.03's d2ab5891),
  as :mod:`.frames` already reads it;
- the pulse processor triggers no estimate: per frame it reports at most one station whose
  second sweep completed, and ``lighthouse_core.c`` (``usePulseResult``) calibrates, converts,
  throttles and estimates from the result struct.

Unchanged since 2021.06 and imported from :mod:`.frames`: the cycle periods, the 24-bit
timestamp arithmetic (``TS_DIFF``, ``TS_ABS_DIFF_LARGER_THAN``), ``processWorkspaceBlock``,
the workspace's limits; ``lighthouse_calibration.c`` is :func:`.calibration.correct`, the
V2-to-V1 conversion (``pulseProcessorV2ConvertToV1Angles``) :func:`.calibration.lh2_to_lh1`.
``lighthouse_geometry.c`` changed its signature (two geometries instead of an array of two) and
``vec_length``'s square root (cf_math.h's ``arm_sqrt``: the same ``arm_sqrt_f32``, but a NaN or
negative argument fails an ASSERT where 2021 read 0; finite angles never give one), so
:mod:`.crossing_beam` holds for both builds.

The interface is :class:`frames.PulseProcessor`'s, so the mock's deck runs either: built from
the onboard :class:`~.system.LighthouseSystem`, a :class:`~.registry.PulseProcessorSpec` and
``on_angles(channel, t_us, raw)``; ``feed(frame)``; ``latest_ts``. ``on_angles`` is where the
2026.08 core's ``usePulseResult`` runs (``raw``: the station's ``(sensor, sweep)`` float32 angles,
which :attr:`PulseProcessorV2.result` holds too); ``out`` stays empty, for the 2021 crossing-beam
trigger lives in the core now.
"""
from __future__ import annotations

import numpy as np

from lhlink.protocol.firmware import FIRMWARE_RELEASE

from ..errors import EstimatorInputError
from .calibration import correct, lh2_to_lh1
from .constants import LH2, N_SENSORS, N_SWEEPS
# the 2021 port's rules that 2026.08 kept: TS_DIFF, TS_ABS_DIFF_LARGER_THAN,
# augmentFramesInWorkspace, pulseProcessorV2SweepBlock_t, processWorkspaceBlock
from .frames import (CYCLE_PERIODS, MAX_TICKS_BETWEEN_SWEEP_STARTS, MAX_TICKS_SENSOR_TO_SENSOR,
                     TICKS_PER_US, WORKSPACE_SLOTS, Frame, PulseProcessor, _abs_diff_larger,
                     _augment, _Block, _diff, _firmware_block)
from .ootx import OotxDecoder
from .registry import PulseProcessorSpec
from .system import LighthouseSystem

DEFAULT_MAX_N_BS = 4
"""``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``'s default (src/deck/drivers/src/Kconfig)."""
MAX_N_BS_RANGE = (2, len(CYCLE_PERIODS))  # its Kconfig range, 2-16
MIN_TICKS_BETWEEN_SLOW_BITS = (887000 // 2) * 8 // 10
"""80 % of the shortest revolution: a channel's rotor zeros this far apart carry a new OOTX bit."""

_PERIOD_US = tuple(p // TICKS_PER_US for p in CYCLE_PERIODS)  # cyclePeriodToMicroseconds
_TWO_PI = np.float32(2 * np.pi)  # 2 * M_PI_F: the same float32
_PI = np.float32(np.pi)  # M_PI_F
_SWEEP_SHIFT = np.array([np.pi / 3, -np.pi / 3], np.float32)  # +-(M_PI_F / 3.0f), the same float32s
_NO_ANGLES = np.zeros((N_SENSORS, N_SWEEPS), np.float32)  # the result struct's zeroed memory


def calculate_angles(first_offsets, second_offsets, channel: int) -> np.ndarray:
    """``calculateAngles``: a revolution's two blocks' offsets (ticks since the rotor's zero, per
    sensor) into raw sweep angles ``(sensor, sweep)``, float32 in the firmware's order of
    operations: ``offset * 2 * M_PI_F / period - M_PI_F +- M_PI_F / 3.0f``."""
    offsets = np.array((first_offsets, second_offsets), np.float32).T
    return offsets * _TWO_PI / np.float32(CYCLE_PERIODS[channel]) - _PI + _SWEEP_SHIFT


class PulseResult:
    """``pulseProcessorResult_t`` of an LH2 deck, per station (base station index = channel):
    the raw ``angles`` the pulse processor writes, the ``corrected`` ones calibration writes,
    ``valid`` (``validCount``: 2, both sweeps, or 0), the LH1-form ``v1_corrected``/``v1_valid``
    the core's V2-to-V1 conversion writes (``baseStationMeasurementsLh1``: the crossing beam and
    the ``lighthouse`` log group's ``angle0x`` ... read them; their raw ``angles`` stay zero on
    LH2), and ``last_us``, when a station's angles were last calculated.

    The firmware keeps a count per sensor; on LH2 all four are written together
    (``calculateAngles``, ``pulseProcessorClear``, ``convertV2AnglesToV1Angles``), so one count
    per station is the same. Arrays are replaced, never written in place: one handed out (to
    ``on_angles``) keeps its values."""

    def __init__(self, n_bs: int):
        self.n_bs = n_bs
        self.angles = [_NO_ANGLES] * n_bs
        self.corrected = [_NO_ANGLES] * n_bs
        self.valid = [0] * n_bs
        self.v1_corrected = [_NO_ANGLES] * n_bs
        self.v1_valid = [0] * n_bs
        self.last_us = [0] * n_bs
        self.measurement_type = 0  # lighthouseBaseStationType_t: LH2 once angles were measured

    def clear(self, bs: int) -> None:
        """``pulseProcessorClear`` (and ``pulseProcessorProcessed``, the same on LH2: its
        ``processValidAngles`` does nothing for V2): the station's angles no longer valid."""
        self.valid[bs] = self.v1_valid[bs] = 0

    processed = clear

    def all_clear(self) -> None:
        """``pulseProcessorAllClear``: the core's answer to two sync frames in a row."""
        for bs in range(self.n_bs):
            self.clear(bs)

    def apply_calibration(self, bs: int, calibration: np.ndarray | None) -> bool:
        """``pulseProcessorApplyCalibration``: the station's raw angles corrected by its
        calibration ``(sweep, field)`` (``lighthouseCalibrationApplyV2``), or copied when it
        has none (``calibration`` None: ``bsCalibration[bs].valid`` false); whether it had."""
        if calibration is None:
            self.corrected[bs] = self.angles[bs]  # lighthouseCalibrationApplyNothing
            return False
        calib = np.broadcast_to(np.asarray(calibration), (N_SENSORS,) + np.shape(calibration))
        self.corrected[bs] = correct(self.angles[bs], calib, LH2)
        return True

    def convert_v2_to_v1(self) -> None:
        """``convertV2AnglesToV1Angles`` (lighthouse_core.c): every station with both sweeps
        gets its corrected angles in LH1 form (``pulseProcessorV2ConvertToV1Angles``), every
        other one none."""
        for bs in range(self.n_bs):
            if self.valid[bs] == N_SWEEPS:
                self.v1_corrected[bs] = lh2_to_lh1(self.corrected[bs])
                self.v1_valid[bs] = N_SWEEPS
            else:
                self.v1_valid[bs] = 0


class PulseProcessorV2:
    """Firmware 2026.08's LH2 pulse processor, frame by frame (see the module's docstring).

    ``feed`` a frame as ``lighthouse_core.c``'s ``processFrame`` hands it over; when a station's
    second sweep completes, ``on_angles(channel, t_us, raw)`` is called, at most once per frame
    (``handleAngles`` reports the last block of the workspace that paired, though every pairing
    writes its station's angles into :attr:`result`); after ``feed``, ``calibration_decoded``
    says whether the frame completed a station's OOTX calibration frame (``calibDataIsDecoded``:
    ``decoders[channel]`` holds it). ``max_n_bs``: ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``."""

    def __init__(self, system: LighthouseSystem, spec: PulseProcessorSpec, on_angles=None,
                 max_n_bs: int = DEFAULT_MAX_N_BS):
        if not MAX_N_BS_RANGE[0] <= max_n_bs <= MAX_N_BS_RANGE[1]:
            raise EstimatorInputError(f"max_n_bs {max_n_bs}: CONFIG_DECK_LIGHTHOUSE_MAX_N_BS is "
                                      f"{MAX_N_BS_RANGE[0]} to {MAX_N_BS_RANGE[1]}")
        if spec.relaxed or LH2 not in spec.system_types:
            raise EstimatorInputError(f"pulse processor {spec.name!r} (firmware {spec.build}): "
                                      "not firmware 2026.08's LH2 one")
        self.system = system  # read by nothing here: the core holds calibration and geometry
        self.spec = spec
        self.on_angles = on_angles
        self.max_n_bs = max_n_bs
        self.slots: list[Frame] = []  # pulseWorkspace
        self.latest_ts = 0
        # v2.blocks, zeroed at boot: channel 0, rotor zero at tick 0
        self.blocks = [_Block(0, [0] * N_SENSORS, 0) for _ in range(max_n_bs)]
        self.ootx_ts = [0] * max_n_bs  # v2.ootxTimestamps
        self.decoders = [OotxDecoder() for _ in range(max_n_bs)]
        self.received = [False] * max_n_bs  # receivedBsSweep
        self.result = PulseResult(max_n_bs)
        self._holding: set[int] = set()  # stations whose angles the processor calculated since
        # they were last cleared: only their valid counts (and the core's V1 ones, which follow
        # them) can be non-zero
        self.calibration_decoded = False
        self.out: list = []  # the 2021 interface's triggered estimates: none here (see above)
        self.groups = self.groups_used = 0  # workspaces processed, and those giving blocks
        self.pairs: dict[int, int] = {}  # per channel, angle sets calculated

    def feed(self, f: Frame) -> None:
        """``pulseProcessorV2ProcessPulse`` on one frame, arriving at ``f.t_us``
        (``usecTimestamp()``)."""
        self.calibration_decoded = self._handle_calibration_data(f)
        self._clear_stale_angles_after_timeout(f.t_us)
        blocks: list[_Block] = []
        if _abs_diff_larger(f.ts, self.latest_ts, MAX_TICKS_SENSOR_TO_SENSOR):  # processFrame
            blocks = self._process_workspace(self.slots)
            self.slots = []
        self.latest_ts = f.ts
        if len(self.slots) < WORKSPACE_SLOTS:  # storePulse
            self.slots.append(f)
        else:
            self.slots = []
        reported: int | None = None
        for block in blocks:  # handleAngles
            ch = block.channel
            if ch < self.max_n_bs:
                previous = self.blocks[ch]
                if previous.channel == ch and not _abs_diff_larger(
                        block.ts0, previous.ts0, MAX_TICKS_BETWEEN_SWEEP_STARTS):  # isBlockPairGood
                    self._calculate_angles(block, previous, f.t_us)
                    reported = ch
                else:
                    self.blocks[ch] = block
        if reported is not None and self.on_angles is not None:
            self.on_angles(reported, f.t_us, self.result.angles[reported])

    def _handle_calibration_data(self, f: Frame) -> bool:
        """``handleCalibrationData``: a decoded frame with an offset whose rotor zero is a new
        revolution's hands that revolution's slow bit to its channel's OOTX decoder."""
        ch = f.channel
        if ch is None or ch >= self.max_n_bs or not f.offset:
            return False
        ts0 = _diff(f.ts, f.offset)
        full = False
        if _abs_diff_larger(ts0, self.ootx_ts[ch], MIN_TICKS_BETWEEN_SLOW_BITS):
            full = self.decoders[ch].process_bit(f.slow_bit)
        self.ootx_ts[ch] = ts0
        return full

    def _clear_stale_angles_after_timeout(self, now_us: int) -> None:
        """``clearStaleAnglesAfterTimeout``: a station not calculated within one of its
        revolutions is cleared (the firmware's unsigned difference: an earlier time too)."""
        result = self.result
        for bs in tuple(self._holding):  # the others hold nothing to clear
            if not result.valid[bs] and not result.v1_valid[bs]:
                self._holding.discard(bs)
            elif not 0 <= now_us - result.last_us[bs] <= _PERIOD_US[bs]:
                result.clear(bs)
                self._holding.discard(bs)

    def _process_workspace(self, slots: list[Frame]) -> list[_Block]:
        """``processWorkspace``: one or two blocks of four frames, all good, or none."""
        if not slots:
            return []
        self.groups += 1
        slots = _augment(slots)
        if len(slots) < N_SENSORS or len(slots) % N_SENSORS:
            return []
        found = [_firmware_block(slots[k:k + N_SENSORS]) for k in range(0, len(slots), N_SENSORS)]
        blocks = [b for b in found if b is not None]
        if len(blocks) < len(found):
            return []  # one bad block rejects the whole workspace
        self.groups_used += 1
        return blocks

    def _calculate_angles(self, latest: _Block, previous: _Block, now_us: int) -> None:
        ch = latest.channel
        result = self.result
        result.angles[ch] = calculate_angles(previous.offsets, latest.offsets, ch)
        result.valid[ch] = N_SWEEPS
        result.last_us[ch] = now_us
        self._holding.add(ch)
        result.measurement_type = LH2
        self.pairs[ch] = self.pairs.get(ch, 0) + 1

    def clear_outdated(self, bs: int) -> None:
        """``pulseProcessorClearOutdated``, as the core calls it on a station it uses: a
        station seen again before every other one was clears those not seen since."""
        if self.received[bs]:
            for other in range(self.max_n_bs):
                if not self.received[other]:
                    self.result.clear(other)
                self.received[other] = False
        self.received[bs] = True


def lh2_processor(system: LighthouseSystem, spec: PulseProcessorSpec, on_angles=None,
                  max_n_bs: int = DEFAULT_MAX_N_BS):
    """The LH2 pulse processor ``spec`` stands for: firmware 2026.08's for its entries, else the
    2021 port with its crossing-beam trigger (channels 0 and 1, whatever ``max_n_bs``)."""
    if spec.build == FIRMWARE_RELEASE:
        return PulseProcessorV2(system, spec, on_angles, max_n_bs)
    return PulseProcessor(system, spec, on_angles)


def station_frames(frames: list[Frame], system: LighthouseSystem, spec: PulseProcessorSpec,
                   max_n_bs: int = DEFAULT_MAX_N_BS) -> tuple[PulseProcessorV2, list]:
    """Offline: ``frames`` through the processor, and what it reported, in order:
    ``(t_us, channel, raw (sensor, sweep))``."""
    reported: list = []
    p = PulseProcessorV2(system, spec, lambda ch, t_us, raw: reported.append((t_us, ch, raw)),
                         max_n_bs)
    for f in frames:
        p.feed(f)
    return p, reported

