"""A base station's calibration over the air (OOTX): one slow bit per rotor revolution, decoded
as firmware 2026.08 does (``ootx_decoder.c``, which 2026.08 made check the frame's CRC-32), and
the info block read into a calibration (``lighthouseCalibrationInitFromFrame``,
``lighthouse_calibration.c``). :func:`bits` is the other way, what a station sends, for the mock
and tests. The bits come from :class:`lhlink.estimate.pulse_v2.PulseProcessorV2`
(``handleCalibrationData``).

The stream: 17 zeros and a one (the preamble), then 16-bit words, most significant bit first,
each followed by a stuffing one: the length in bytes (little-endian), the info block two bytes
a word, its CRC-32 (little-endian, two words).
"""
from __future__ import annotations

import struct
import zlib

from lhlink.protocol.lighthouse_mem import SWEEP_FIELDS, Calibration, SweepCalibration

OOTX_MAX_FRAME_LENGTH = 43
PREAMBLE_ZEROS = 17
INFO_BLOCK = struct.Struct("<HI4eBB2e3b4eBB4e")
"""``struct ootxDataFrame_s`` (packed): protocol/firmware version, id, phase0/1, tilt0/1,
unlockCount, hwVersion, curve0/1, accelX/Y/Z, gibphase0/1, gibmag0/1, mode, faults,
ogeephase0/1, ogeemag0/1 (half floats)."""
_RX_LENGTH, _RX_DATA, _RX_CRC0, _RX_CRC1, _RX_DONE = range(5)


def _betole(word: int) -> int:
    return ((word & 0xFF00) >> 8) | ((word & 0xFF) << 8)


class OotxDecoder:
    """``ootxDecoderState_t`` and ``ootxDecoderProcessBit``, bit for bit; ``data`` holds the
    received words (``betole``'d, so their little-endian bytes are the stream's bytes)."""

    def __init__(self):
        self.frame_length = 0
        self.current_word = 0
        self.crc32 = 0
        self.bit_in_word = 0
        self.word_received = 0
        self.synchronized = False
        self.n_zeros = 0
        self.rx_state = _RX_LENGTH
        self.is_fully_decoded = False
        self.data = [0] * ((OOTX_MAX_FRAME_LENGTH + 1) // 2)

    def process_bit(self, data: int) -> bool:
        """One slow bit; whether it completed a frame whose CRC holds."""
        data &= 1
        if self.n_zeros == PREAMBLE_ZEROS and data == 1:
            self.synchronized = True
            self.bit_in_word = self.word_received = 0
            self.rx_state = _RX_LENGTH
            self.is_fully_decoded = False
            return False
        self.n_zeros = self.n_zeros + 1 if data == 0 else 0
        if self.synchronized:
            if self.bit_in_word == 16:  # the stuffing bit
                if data == 0:  # framing error
                    self.synchronized = self.is_fully_decoded = False
                    return False
                self.bit_in_word = 0
                if self.rx_state == _RX_DONE:  # the stuffing bit after CRC1: done
                    valid = zlib.crc32(self.frame()) == self.crc32
                    self.is_fully_decoded = valid
                    self.synchronized = False
                    return valid
                self.is_fully_decoded = False
                return False
            self.current_word = ((self.current_word << 1) | data) & 0xFFFF
            self.bit_in_word += 1
            if self.bit_in_word == 16:
                self._word()
                if not self.synchronized:
                    self.is_fully_decoded = False
                    return False
        self.is_fully_decoded = False
        return False

    def _word(self) -> None:
        if self.rx_state == _RX_LENGTH:
            self.frame_length = _betole(self.current_word)
            if self.frame_length > OOTX_MAX_FRAME_LENGTH:
                self.synchronized = False
                return
            self.rx_state = _RX_DATA
        elif self.rx_state == _RX_DATA:
            self.data[self.word_received] = _betole(self.current_word)
            self.word_received += 1
            if 2 * self.word_received >= self.frame_length:
                self.rx_state = _RX_CRC0
        elif self.rx_state == _RX_CRC0:
            self.crc32 = _betole(self.current_word)
            self.rx_state = _RX_CRC1
        elif self.rx_state == _RX_CRC1:
            self.crc32 |= _betole(self.current_word) << 16
            self.rx_state = _RX_DONE

    def frame(self) -> bytes:
        """The received frame's bytes (``frameLength`` of them, as the CRC covers)."""
        return b"".join(w.to_bytes(2, "little") for w in self.data)[:self.frame_length]

    def calibration(self) -> Calibration:
        """``lighthouseCalibrationInitFromFrame`` on the frame (the union's bytes: a shorter
        frame leaves the rest of the block as it was)."""
        block = b"".join(w.to_bytes(2, "little") for w in self.data)[:INFO_BLOCK.size]
        return calibration_of(block)


def calibration_of(block: bytes) -> Calibration:
    """``lighthouseCalibrationInitFromFrame``: an info block's sweep fields and id; valid."""
    (_, uid, phase0, phase1, tilt0, tilt1, _, _, curve0, curve1, _, _, _, gibphase0, gibphase1,
     gibmag0, gibmag1, _, _, ogeephase0, ogeephase1, ogeemag0, ogeemag1) = INFO_BLOCK.unpack(block)
    return Calibration((SweepCalibration(phase0, tilt0, curve0, gibmag0, gibphase0, ogeemag0,
                                         ogeephase0),
                        SweepCalibration(phase1, tilt1, curve1, gibmag1, gibphase1, ogeemag1,
                                         ogeephase1)), uid, True)


def info_block(calibration: Calibration, uid: int | None = None) -> bytes:
    """A station's info block carrying ``calibration`` (its fields rounded to half floats, as a
    station sends them) and ``uid`` (default: the calibration's)."""
    s0, s1 = (dict(zip(SWEEP_FIELDS, s.values())) for s in calibration.sweeps)
    return INFO_BLOCK.pack(
        0, calibration.uid if uid is None else uid, s0["phase"], s1["phase"], s0["tilt"],
        s1["tilt"], 0, 0, s0["curve"], s1["curve"], 0, 0, 0, s0["gibphase"], s1["gibphase"],
        s0["gibmag"], s1["gibmag"], 0, 0, s0["ogeephase"], s1["ogeephase"], s0["ogeemag"],
        s1["ogeemag"])


def bits(block: bytes) -> list[int]:
    """The slow bits a station sends for one frame carrying ``block``: preamble, length, the
    block, its CRC-32, each word followed by its stuffing one."""
    padded = block + b"\0" * (len(block) % 2)
    words = [_betole(len(block))]
    words += [int.from_bytes(padded[k:k + 2], "big") for k in range(0, len(padded), 2)]
    crc = zlib.crc32(block)
    words += [_betole(crc & 0xFFFF), _betole(crc >> 16)]
    out = [0] * PREAMBLE_ZEROS + [1]
    for w in words:
        out += [(w >> (15 - k)) & 1 for k in range(16)] + [1]
    return out
