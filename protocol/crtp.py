"""CRTP, the Crazyflie's packet protocol: header layout, ports, channels, service commands.

One packet is a header byte ``port << 4 | link bits | channel`` and up to 30
payload bytes. Over cflib's UDP driver each datagram carries one packet.
Values are those cflib's client code sends and expects (read from its source).

``loads``/``dumps`` convert one packet; ``load``/``dump`` read and write a
capture file of timed packets in both directions (layout in SPEC.md).
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass

from . import output
from .errors import FormatError

MAX_PAYLOAD = 30
# What lhlink's mock writes on the console of a second client while another owns the link (a
# Crazyflie serves one link; UDP has no connections to refuse)
LINK_TAKEN = "another client is connected to this Crazyflie; it keeps the link"


class Port:
    CONSOLE = 0x0
    PARAM = 0x2
    COMMANDER = 0x3
    MEM = 0x4
    LOGGING = 0x5
    LOCALIZATION = 0x6
    COMMANDER_GENERIC = 0x7
    SETPOINT_HL = 0x8
    SUPERVISOR = 0x9
    PLATFORM = 0xD
    LINKCTRL = 0xF


class LinkCtrl:
    ECHO = 0
    SOURCE = 1  # answered with the platform name
    NULL = 3  # header 0xFF: the scan probe and keep-alive
    SOURCE_NAME = b"Bitcraze Crazyflie"


class Platform:
    COMMAND = 0
    VERSION = 1
    APP = 2
    SET_CONT_WAVE = 0
    REQUEST_ARMING = 1
    REQUEST_CRASH_RECOVERY = 2
    USER_NOTIFICATION = 3
    VERSION_GET_PROTOCOL = 0
    VERSION_GET_FIRMWARE = 1
    VERSION_GET_DEVICE_TYPE = 2


class Toc:
    CHANNEL = 0
    ITEM_V1 = 0
    INFO_V1 = 1
    ITEM_V2 = 2
    INFO_V2 = 3


class Param:
    TOC = 0
    READ = 1
    WRITE = 2
    MISC = 3
    MISC_SET_BY_NAME = 0
    MISC_VALUE_UPDATED = 1
    MISC_GET_EXTENDED_TYPE = 2
    MISC_GET_DEFAULT_VALUE = 6
    # TOC type byte: low nibble type, 0x40 read-only, 0x10 extended
    TYPES = {"uint8_t": 0x08, "uint16_t": 0x09, "uint32_t": 0x0A, "uint64_t": 0x0B,
             "int8_t": 0x00, "int16_t": 0x01, "int32_t": 0x02, "int64_t": 0x03,
             "FP16": 0x05, "float": 0x06, "double": 0x07}
    READ_ONLY = 0x40


class Log:
    TOC = 0
    SETTINGS = 1
    DATA = 2
    CREATE_BLOCK = 0
    APPEND_BLOCK = 1
    DELETE_BLOCK = 2
    START = 3
    STOP = 4
    RESET = 5
    CREATE_BLOCK_V2 = 6
    APPEND_BLOCK_V2 = 7
    TYPES = {"uint8_t": 0x01, "uint16_t": 0x02, "uint32_t": 0x03, "int8_t": 0x04,
             "int16_t": 0x05, "int32_t": 0x06, "float": 0x07, "FP16": 0x08}


class Mem:
    INFO = 0
    READ = 1
    WRITE = 2
    INFO_VERSION = 0
    INFO_COUNT = 1
    INFO_DETAILS = 2
    MAX_READ = 24  # data bytes one read reply carries
    TYPE_EEPROM = 0x00
    TYPE_ONE_WIRE = 0x01
    TYPE_TRAJECTORY = 0x12
    TYPE_LIGHTHOUSE = 0x14
    TYPE_MEMORY_TESTER = 0x15
    TYPE_USD = 0x16
    TYPE_DECK = 0x19
    TYPE_SIM_MOCAP = 0xF0  # lhlink's mock only: its simulated motion capture (mocapNN.npy)


class Localization:
    POSITION = 0
    GENERIC = 1
    EMERGENCY_STOP = 3
    EMERGENCY_STOP_WATCHDOG = 4
    LH_ANGLE_STREAM = 10  # the sweep-angle streams (lhlink.protocol.angle_stream)
    LH_PERSIST_DATA = 11
    LH_MATCHED_ANGLE_STREAM = 12


class HighLevel:
    SET_GROUP_MASK = 0
    STOP = 3
    GO_TO = 4
    START_TRAJECTORY = 5
    DEFINE_TRAJECTORY = 6
    TAKEOFF_2 = 7
    LAND_2 = 8
    GO_TO_2 = 12
    START_TRAJECTORY_2 = 13


@dataclass(frozen=True)
class Packet:
    """One CRTP packet; a payload longer than :data:`MAX_PAYLOAD` is refused when it is made,
    so no such packet exists to be answered, echoed or sent (``FormatError``)."""
    port: int
    channel: int
    data: bytes = b""

    def __post_init__(self):
        if len(self.data) > MAX_PAYLOAD:
            raise FormatError(f"CRTP payload of {len(self.data)} bytes exceeds {MAX_PAYLOAD}")

    @property
    def header(self) -> int:
        return (self.port & 0x0F) << 4 | 0x3 << 2 | (self.channel & 0x03)

    def to_bytes(self) -> bytes:
        return bytes([self.header]) + bytes(self.data)

    @classmethod
    def from_bytes(cls, raw: bytes) -> "Packet":
        if not raw:
            raise FormatError("empty CRTP packet")
        return cls(raw[0] >> 4, raw[0] & 0x03, bytes(raw[1:]))


def loads(raw: bytes) -> Packet:
    """One packet from its bytes (header byte, payload)."""
    return Packet.from_bytes(raw)


def dumps(packet: Packet) -> bytes:
    return packet.to_bytes()


CAPTURE_MAGIC = b"CRTPcap1"
TO_CRAZYFLIE, FROM_CRAZYFLIE = 0, 1
_CAPTURE_RECORD = struct.Struct("<dBB")  # time s, direction, packet length


@dataclass(frozen=True)
class Captured:
    t_s: float
    direction: int  # TO_CRAZYFLIE or FROM_CRAZYFLIE
    packet: Packet


def dump(packets: list[Captured], path: str | os.PathLike, force: bool = False) -> None:
    """A capture file: the magic, then per packet its time, direction, length and bytes."""
    out = bytearray(CAPTURE_MAGIC)
    for c in packets:
        raw = dumps(c.packet)
        out += _CAPTURE_RECORD.pack(c.t_s, c.direction, len(raw)) + raw
    output.write(path, bytes(out), force)


def load(path: str | os.PathLike) -> list[Captured]:
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(CAPTURE_MAGIC):
        raise FormatError(f"{path}: not a CRTP capture (no {CAPTURE_MAGIC!r} at byte 0)")
    out, at = [], len(CAPTURE_MAGIC)
    while at < len(data):
        if at + _CAPTURE_RECORD.size > len(data):
            raise FormatError(f"{path}: capture cut inside a record header at byte {at}")
        t, direction, n = _CAPTURE_RECORD.unpack_from(data, at)
        at += _CAPTURE_RECORD.size
        if n == 0 or at + n > len(data) or n > MAX_PAYLOAD + 1:
            raise FormatError(f"{path}: bad packet length {n} at byte {at - 1}")
        out.append(Captured(t, direction, loads(data[at:at + n])))
        at += n
    return out
