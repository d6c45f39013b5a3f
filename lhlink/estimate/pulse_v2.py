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
2026.08 core's ``usePulseResult`` runs (``raw``: a copy of the station's ``(sensor, sweep)``
float32 angles in :attr:`PulseProcessorV2.result`); ``out`` stays empty, for the 2021
crossing-beam trigger lives in the core now. :class:`PulseResult` is the one result struct:
the processor writes it (the core's, handed over as ``result``), the core
(:mod:`.lighthouse_core_v2`) calibrates, converts and clears it.
"""
from __future__ import annotations

import numpy as np

from lhlink.protocol.firmware import FIRMWARE_RELEASE

from ..errors import EstimatorInputError
from .calibration import correct, lh2_to_lh1
from .constants import LH1, LH2, N_SENSORS, N_SWEEPS
# the 2021 port's rules that 2026.08 kept: TS_DIFF, TS_ABS_DIFF_LARGER_THAN,
# augmentFramesInWorkspace, pulseProcessorV2SweepBlock_t, processWorkspaceBlock
from .frames import (CYCLE_PERIODS, MAX_TICKS_BETWEEN_SWEEP_STARTS, MAX_TICKS_SENSOR_TO_SENSOR,
                     TICKS_PER_US, WORKSPACE_SLOTS, Frame, PulseProcessor, _abs_diff_larger,
                     _augment, _Block, _diff, _firmware_block, calculate_angles)
from .ootx import OotxDecoder
from .registry import PulseProcessorSpec
from .system import LighthouseSystem

DEFAULT_MAX_N_BS = 4
"""``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``'s default (src/deck/drivers/src/Kconfig)."""
MAX_N_BS_RANGE = (2, len(CYCLE_PERIODS))  # its Kconfig range, 2-16
MIN_TICKS_BETWEEN_SLOW_BITS = (887000 // 2) * 8 // 10
"""80 % of the shortest revolution: a channel's rotor zeros this far apart carry a new OOTX bit."""

V1, V2 = 0, 1
"""Index of ``baseStationMeasurementsLh1`` / ``...Lh2`` in :class:`PulseResult`'s arrays."""
_PERIOD_US = tuple(p // TICKS_PER_US for p in CYCLE_PERIODS)  # cyclePeriodToMicroseconds


class PulseResult:
    """``pulseProcessorResult_t`` (pulse_processor.h), the one struct the pulse processor writes
    and the core reads (lighthouse_core.c's ``angles``), and the ``pulse_processor.c`` calls
    on it: per station and sensor the raw ``angles`` and the ``corrected`` ones, and
    ``valid`` (``validCount``), for V1 (``[V1]``: LH1 stations, LH2 ones once converted) and V2
    (``[V2]``: LH2 as measured); ``last_us`` (``lastUsecTimestamp``), when a station's LH2
    angles were last calculated; ``measurement_type``, the system the angles came from.

    Arrays are updated in place (the ``lighthouse`` log group reads them where they are); a
    station's angles handed out are a copy."""

    def __init__(self, n_bs: int = DEFAULT_MAX_N_BS):
        self.n_bs = n_bs
        self.angles = np.zeros((2, n_bs, N_SENSORS, N_SWEEPS), np.float32)
        self.corrected = np.zeros((2, n_bs, N_SENSORS, N_SWEEPS), np.float32)
        self.valid = np.zeros((2, n_bs, N_SENSORS), np.int64)
        self.measurement_type = 0  # lighthouseBaseStationType_t: set once angles were measured
        self.last_us = [0] * n_bs
        self._period_us = _PERIOD_US[:n_bs]

    def clear(self, bs: int) -> None:
        """``pulseProcessorClear`` and ``pulseProcessorProcessed`` (their ``processValidAngles``
        is the V1 processor's quality bookkeeping, not kept here): the station's angles no
        longer valid, V1 and V2."""
        self.valid[:, bs] = 0

    processed = clear

    def all_clear(self) -> None:
        """``pulseProcessorAllClear``: two sync frames in a row, the deck sees no light."""
        self.valid[:] = 0

    def clear_stale(self, now_us: int) -> None:
        """``clearStaleAnglesAfterTimeout`` (pulse_processor_v2.c, on every frame): a station
        whose angles were not calculated within one revolution of its rotor (in us) is cleared;
        the firmware's difference is unsigned, so a calculation in the future clears too."""
        for bs, (last_us, period_us) in enumerate(zip(self.last_us, self._period_us)):
            if not 0 <= now_us - last_us <= period_us:  # (on every frame: no numpy here)
                self.valid[:, bs] = 0

    def set_lh2(self, bs: int, raw: np.ndarray, now_us: int) -> None:
        """``calculateAngles``'s write for a station's ``(sensor, sweep)`` raw angles (NaN where a
        sweep was missed, which the ideal deck's do and the v2 processor's never are): a sensor
        with both sweeps gets them, valid 2; the others keep their old angles, valid 0."""
        both = ~np.isnan(raw).any(axis=1)
        self.angles[V2, bs][both] = raw[both]
        self.valid[V2, bs] = np.where(both, N_SWEEPS, 0)
        self.last_us[bs] = now_us
        self.measurement_type = LH2

    def set_lh1(self, bs: int, raw: np.ndarray) -> None:
        """A V1 station's angles: each sweep seen counts toward ``validCount``."""
        seen = ~np.isnan(raw)
        self.angles[V1, bs][seen] = raw[seen]
        self.valid[V1, bs] = seen.sum(axis=1)
        self.measurement_type = LH1

    def apply_calibration(self, bs: int, calibration: np.ndarray | None) -> bool:
        """``pulseProcessorApplyCalibration``: all four sensors' angles of the measured type
        corrected by the station's calibration ``(sweep, field)`` (``lighthouseCalibrationApplyV2``
        or ``...V1``), or copied when it has none (``calibration`` None: ``bsCalibration[bs]``
        not valid; ``lighthouseCalibrationApplyNothing``); whether it had."""
        which, system_type = (V2, LH2) if self.measurement_type == LH2 else (V1, LH1)
        if calibration is None:
            self.corrected[which, bs] = self.angles[which, bs]
            return False
        calib = np.broadcast_to(calibration, (N_SENSORS,) + np.shape(calibration))
        self.corrected[which, bs] = correct(self.angles[which, bs], calib, system_type)
        return True

    def convert_v2_to_v1(self) -> None:
        """``convertV2AnglesToV1Angles`` (lighthouse_core.c): every station's sensors with both
        V2 sweeps get their corrected angles in LH1 form (``pulseProcessorV2ConvertToV1Angles``),
        valid 2; every other sensor's V1 angles are not valid."""
        both = self.valid[V2] == N_SWEEPS
        if both.any():
            self.corrected[V1][both] = lh2_to_lh1(self.corrected[V2][both])
        self.valid[V1] = np.where(both, self.valid[V2], 0)


def clear_outdated(received: np.ndarray, result: PulseResult, bs: int) -> None:
    """``pulseProcessorClearOutdated`` on the core's ``receivedBsSweep`` (``received``, one flag
    per station): a station used again before every other one was clears those not seen since."""
    if received[bs]:
        for other in range(result.n_bs):
            if not received[other]:
                result.clear(other)
            received[other] = False
    received[bs] = True


class PulseProcessorV2:
    """Firmware 2026.08's LH2 pulse processor, frame by frame (see the module's docstring).

    ``feed`` a frame as ``lighthouse_core.c``'s ``processFrame`` hands it over; every station
    whose second sweep completes has its angles written into :attr:`result`, and the last of
    them is reported, ``on_angles(channel, t_us, raw)``, at most once per frame
    (``handleAngles``'s out-parameters: a workspace pairing two stations reports the later,
    the other's angles wait in the struct); after ``feed``, ``calibration_decoded`` says
    whether the frame completed a station's OOTX calibration frame (``calibDataIsDecoded``:
    ``decoders[channel]`` holds it). ``max_n_bs``: ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``;
    ``result``: the struct it writes (``pulseProcessorProcessPulse``'s ``angles``: the core's),
    a new one by default."""

    def __init__(self, system: LighthouseSystem, spec: PulseProcessorSpec, on_angles=None,
                 max_n_bs: int = DEFAULT_MAX_N_BS, result: PulseResult | None = None):
        if not MAX_N_BS_RANGE[0] <= max_n_bs <= MAX_N_BS_RANGE[1]:
            raise EstimatorInputError(f"max_n_bs {max_n_bs}: CONFIG_DECK_LIGHTHOUSE_MAX_N_BS is "
                                      f"{MAX_N_BS_RANGE[0]} to {MAX_N_BS_RANGE[1]}")
        if spec.relaxed or LH2 not in spec.system_types:
            raise EstimatorInputError(f"pulse processor {spec.name!r} (firmware {spec.build}): "
                                      "not firmware 2026.08's LH2 one")
        if result is not None and result.n_bs != max_n_bs:
            raise EstimatorInputError(f"a result struct of {result.n_bs} stations for a pulse "
                                      f"processor of {max_n_bs}")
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
        self.result = result if result is not None else PulseResult(max_n_bs)
        self.calibration_decoded = False
        self.out: list = []  # the 2021 interface's triggered estimates: none here (see above)
        self.groups = self.groups_used = 0  # workspaces processed, and those giving blocks
        self.pairs: dict[int, int] = {}  # per channel, angle sets calculated

    def feed(self, f: Frame) -> None:
        """``pulseProcessorV2ProcessPulse`` on one frame, arriving at ``f.t_us``
        (``usecTimestamp()``)."""
        self.calibration_decoded = self._handle_calibration_data(f)
        self.result.clear_stale(f.t_us)  # handleAngles: clearStaleAnglesAfterTimeout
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
            self.on_angles(reported, f.t_us, self.result.angles[V2, reported].copy())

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
        """``calculateAngles``: the pair's angles into the result struct, all four sensors."""
        ch = latest.channel
        self.result.set_lh2(ch, calculate_angles(previous.offsets, latest.offsets, ch), now_us)
        self.pairs[ch] = self.pairs.get(ch, 0) + 1


def lh2_processor(system: LighthouseSystem, spec: PulseProcessorSpec, on_angles=None,
                  max_n_bs: int = DEFAULT_MAX_N_BS, result: PulseResult | None = None):
    """The LH2 pulse processor ``spec`` stands for: firmware 2026.08's for its entries (writing
    into ``result``, the core's struct, when given), else the 2021 port with its crossing-beam
    trigger and angles of its own (channels 0 and 1, whatever ``max_n_bs``)."""
    if spec.build == FIRMWARE_RELEASE:
        return PulseProcessorV2(system, spec, on_angles, max_n_bs, result)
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

