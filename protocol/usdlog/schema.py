"""The uSD log header: which events a file holds and how each record is packed.

A header lists event types; each has an id, a name and typed fields (written as
``"name(T)"`` with a Python ``struct`` letter). Records carry no length, so the
schema alone says how many bytes every record takes.
"""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import LogFormatError, excerpt

MAGIC = 0xBC
VERSIONS = (1, 2)
FIXED_FREQUENCY_ID = 0xFFFF
"""Event id of the special periodic event ``fixedFrequency``."""

TYPE_DTYPES: dict[str, np.dtype] = {
    "B": np.dtype("u1"), "b": np.dtype("i1"),
    "H": np.dtype("<u2"), "h": np.dtype("<i2"),
    "I": np.dtype("<u4"), "i": np.dtype("<i4"),
    "f": np.dtype("<f4"), "e": np.dtype("<f2"),
}
"""The type letters a log may use, with their little-endian numpy dtypes."""

TIMESTAMP_DTYPES: dict[int, np.dtype] = {1: np.dtype("<u4"), 2: np.dtype("<u8")}
"""v1 stamps records with u32 milliseconds, v2 with u64 microseconds."""

RECORD_ID_BYTES = 2
MAX_FIELDS = 65_535
"""Fields a header may declare in all its events together: as many as one event can hold
(the firmware's logs declare a few dozen); more is refused rather than held in memory."""
_VAR_SPEC = re.compile(r"^(.+)\(([A-Za-z])\)$")


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # one of TYPE_DTYPES

    @property
    def dtype(self) -> np.dtype:
        return TYPE_DTYPES[self.type]


@dataclass(frozen=True)
class EventType:
    id: int
    name: str
    fields: tuple[Field, ...]

    @property
    def payload_size(self) -> int:
        return sum(f.dtype.itemsize for f in self.fields)

    def record_size(self, version: int) -> int:
        return RECORD_ID_BYTES + TIMESTAMP_DTYPES[version].itemsize + self.payload_size

    def record_dtype(self, version: int) -> np.dtype:
        """A packed structured dtype for one whole record (id, stamp, fields)."""
        parts = [("id", "<u2"), ("timestamp", TIMESTAMP_DTYPES[version])]
        parts += [(f"f{i}", f.dtype) for i, f in enumerate(self.fields)]
        return np.dtype(parts)

    def struct_format(self, version: int) -> str:
        stamp = "I" if version == 1 else "Q"
        return "<H" + stamp + "".join(f.type for f in self.fields)


def parse_header(data: bytes) -> tuple[int, tuple[EventType, ...], int]:
    """Parse the header; return ``(version, event_types, offset of first record)``."""
    if len(data) < 5:
        raise LogFormatError("file too short for a uSD log header", len(data))
    if data[0] != MAGIC:
        raise LogFormatError(f"bad magic 0x{data[0]:02X} (expected 0xBC)", 0)
    version, n_types = struct.unpack_from("<HH", data, 1)
    if version not in VERSIONS:
        raise LogFormatError(f"unknown log version {version}", 1)
    pos = 5
    types: list[EventType] = []
    ids: set[int] = set()
    names: set[str] = set()
    declared = 0
    for _ in range(n_types):
        start = pos
        event_id, pos = _u16(data, pos)
        name, pos = _cstr(data, pos)
        n_vars, pos = _u16(data, pos)
        declared += n_vars
        if declared > MAX_FIELDS:
            raise LogFormatError(f"more than {MAX_FIELDS} fields declared in all events", pos - 2)
        fields, field_names, event = [], set(), excerpt(name)
        for _ in range(n_vars):
            var_at = pos
            spec, pos = _cstr(data, pos)
            match = _VAR_SPEC.match(spec)
            if not match or match.group(2) not in TYPE_DTYPES:
                raise LogFormatError(f"bad variable spec {excerpt(spec)!r} in event {event!r}",
                                     var_at)
            if match.group(1) in field_names:
                raise LogFormatError(f"variable {excerpt(match.group(1))!r} twice in event "
                                     f"{event!r}", var_at)
            field_names.add(match.group(1))
            fields.append(Field(match.group(1), match.group(2)))
        if event_id in ids or name in names:
            raise LogFormatError(f"event {excerpt(name)!r} (id {event_id}) declared twice", start)
        ids.add(event_id)
        names.add(name)
        types.append(EventType(event_id, name, tuple(fields)))
    return version, tuple(types), pos


def encode_header(version: int, event_types: tuple[EventType, ...] | list[EventType]) -> bytes:
    if version not in VERSIONS:
        raise ValueError(f"unknown log version {version}")
    out = bytearray([MAGIC])
    out += struct.pack("<HH", version, len(event_types))
    for et in event_types:
        out += struct.pack("<H", et.id) + et.name.encode() + b"\0"
        out += struct.pack("<H", len(et.fields))
        for f in et.fields:
            out += f"{f.name}({f.type})".encode() + b"\0"
    return bytes(out)


def _u16(data: bytes, pos: int) -> tuple[int, int]:
    if pos + 2 > len(data):
        raise LogFormatError("header ends inside a number", pos)
    return struct.unpack_from("<H", data, pos)[0], pos + 2


def _cstr(data: bytes, pos: int) -> tuple[str, int]:
    end = data.find(b"\0", pos)
    if end < 0:
        raise LogFormatError("header ends inside a name", pos)
    try:
        text = data[pos:end].decode("ascii")
    except UnicodeDecodeError:
        raise LogFormatError("name is not ASCII text", pos) from None
    if not text or not text.isprintable():
        raise LogFormatError(f"empty or unprintable name {excerpt(text)!r}", pos)
    return text, end + 1
