"""The Lighthouse sweep-angle streams on the localization port (``crtp_localization_service.c``).

A Crazyflie with the Lighthouse deck sends, on port 6 channel 1 (generic
localization), one packet per station whose second sweep it has just
corrected, while ``locSrv.enLhAngleStream`` is set (``LH_ANGLE_STREAM``, type
10); and, while ``locSrv.enLhMtchStm`` counts, groups of such packets for the
stations seen within ``locSrv.maxTimeLhMtchStm`` ms (``LH_MATCHED_ANGLE_STREAM``,
type 12, firmware 2024 and later: 2021.06 has no matched stream). Each carries
sensor 0's two corrected LH1-form angles as floats and the other three sensors'
differences from them (sensor 0's minus theirs) as half floats; a matched
packet ends with its group id (high nibble) and the group's station count
(low nibble).

``single2half`` is the firmware's own float-to-half conversion (``num.c``),
which rounds half up on the mantissa, flushes what is below 2**-14 to zero and
makes larger values infinite. Up to 2021.06 it ORed the rounded mantissa into
the exponent bits, so a mantissa that rounds up to 0x400 lost its carry when
the exponent's low bit was set (the value came out halved); 2026.08 adds it
(``carry=True``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from .crtp import Localization
from .errors import FormatError

LH_ANGLE_STREAM = Localization.LH_ANGLE_STREAM
LH_MATCHED_ANGLE_STREAM = Localization.LH_MATCHED_ANGLE_STREAM
N_SENSORS = 4
N_SWEEPS = 2
_ANGLES = struct.Struct("<BBfHHHfHHH")  # type, station, per sweep: sensor 0 then 3 differences
_MATCHED = struct.Struct("<BBfHHHfHHHB")
MAX_GROUP_ID = 15
MAX_GROUP_STATIONS = 15


def _bits(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


def single2half(value: float, carry: bool = True) -> int:
    """``num.c``'s ``single2half`` of a float32: the half float's 16 bits. ``carry`` False is
    2021.06's expression, where the mantissa's rounding is ORed into the exponent."""
    num = _bits(value)
    s = num >> 31
    e = (num >> 23) & 0xFF
    if e == 255 and num & 0x007FFFFF:
        return 0x7E00  # NaN
    if e > 127 + 15:
        return 0xFC00 if s else 0x7C00  # +/- infinity
    if e < 127 - 15:
        return 0  # no subnormals
    mantissa = ((num >> 13) & 0x3FF) + ((num >> 12) & 0x01)
    exponent = (e - 127 + 15) << 10
    return ((s << 15) | (exponent + mantissa if carry else exponent | mantissa)) & 0xFFFF


def half2single(bits: int) -> float:
    """A half float's value (as cflib's ``fp16_to_float`` decodes it: IEEE binary16)."""
    return struct.unpack("<e", struct.pack("<H", bits & 0xFFFF))[0]


def _f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


@dataclass(frozen=True)
class AnglePacket:
    """One packet of either stream: ``angles[sensor][sweep]`` as the ground decodes them
    (sensor 0's floats, the others sensor 0's minus their half-float difference)."""

    station: int
    angles: tuple  # 4 sensors x 2 sweeps, LH1-form corrected angles (rad)
    group_id: int | None = None  # matched stream only
    group_stations: int | None = None


def dumps(station: int, angles, group: tuple[int, int] | None = None, carry: bool = True) -> bytes:
    """The payload (type byte first) for ``angles[sensor][sweep]`` (LH1-form, rad) of
    ``station``; with ``group`` ``(group id, station count)`` a matched-stream packet.
    The differences are taken in float32, as onboard."""
    fields = []
    for sweep in range(N_SWEEPS):
        first = _f32(float(angles[0][sweep]))
        fields.append(first)
        fields.extend(single2half(_f32(first - _f32(float(angles[k][sweep]))), carry)
                      for k in range(1, N_SENSORS))
    if group is None:
        return _ANGLES.pack(LH_ANGLE_STREAM, station, *fields)
    group_id, count = group
    return _MATCHED.pack(LH_MATCHED_ANGLE_STREAM, station, *fields,
                         (group_id & MAX_GROUP_ID) << 4 | (count & MAX_GROUP_STATIONS))


def loads(payload: bytes) -> AnglePacket:
    """A stream packet's payload (type byte first); anything else raises FormatError."""
    kind = payload[0] if payload else -1
    layout = {LH_ANGLE_STREAM: _ANGLES, LH_MATCHED_ANGLE_STREAM: _MATCHED}.get(kind)
    if layout is None:
        raise FormatError("not a Lighthouse angle-stream packet"
                          + (f" (type {kind})" if payload else " (empty)"))
    if len(payload) != layout.size:
        raise FormatError(f"angle-stream packet of type {kind}: {len(payload)} bytes, "
                          f"not {layout.size}")
    values = layout.unpack(payload)
    station, sweeps = values[1], (values[2:6], values[6:10])
    angles = tuple(tuple(sweeps[w][0] if k == 0 else sweeps[w][0] - half2single(sweeps[w][k])
                         for w in range(N_SWEEPS)) for k in range(N_SENSORS))
    if kind == LH_ANGLE_STREAM:
        return AnglePacket(station, angles)
    return AnglePacket(station, angles, values[10] >> 4, values[10] & MAX_GROUP_STATIONS)

