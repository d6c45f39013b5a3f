"""Write logs in the exact firmware format: header, packed records, CRC-32."""
from __future__ import annotations

import struct
import zlib
from typing import Mapping, Sequence

import numpy as np

from .log import UsdLog
from .schema import EventType, encode_header


def encode(log: UsdLog, *, with_crc: bool = True) -> bytes:
    """Encode a decoded (or built) log; a complete decoded log comes back byte for byte."""
    header = encode_header(log.version, log.event_types)
    sizes = np.array([et.record_size(log.version) for et in log.event_types], np.int64)
    rec_sizes = sizes[log.record_event.astype(np.int64)] if len(sizes) else np.zeros(0, np.int64)
    offsets = len(header) + np.concatenate([[0], np.cumsum(rec_sizes)[:-1]]).astype(np.int64)
    total = len(header) + int(rec_sizes.sum())
    out = np.zeros(total, np.uint8)
    out[:len(header)] = np.frombuffer(header, np.uint8)
    for i, et in enumerate(log.event_types):
        at = offsets[log.record_event == i]
        event = log.events[et.name]
        if len(at) != len(event):
            raise ValueError(f"event {et.name!r}: {len(event)} records but record order lists {len(at)}")
        if not len(at):
            continue
        dtype = et.record_dtype(log.version)
        records = np.zeros(len(at), dtype)
        records["id"] = et.id
        records["timestamp"] = event.timestamp_raw
        for j, f in enumerate(et.fields):
            records[f"f{j}"] = event.fields[f.name]
        out[at[:, None] + np.arange(dtype.itemsize)] = records.view(np.uint8).reshape(len(at), -1)
    data = out.tobytes()
    return data + struct.pack("<I", zlib.crc32(data)) if with_crc else data


def encode_record(event_type: EventType, version: int, timestamp_raw: int,
                  values: Sequence[float | int]) -> bytes:
    """One record, for writers that stream (the mock's uSD deck)."""
    return struct.pack(event_type.struct_format(version), event_type.id, timestamp_raw, *values)


class LogWriter:
    """Build a log incrementally, keeping the running CRC, as the deck does."""

    def __init__(self, version: int, event_types: Sequence[EventType]):
        self.version = version
        self.types: Mapping[str, EventType] = {et.name: et for et in event_types}
        self._chunks = [encode_header(version, tuple(event_types))]
        self._crc = zlib.crc32(self._chunks[0])

    def add(self, event: str, timestamp_raw: int, values: Sequence[float | int]) -> bytes:
        record = encode_record(self.types[event], self.version, timestamp_raw, values)
        self._chunks.append(record)
        self._crc = zlib.crc32(record, self._crc)
        return record

    def body(self) -> bytes:
        return b"".join(self._chunks)

    def finish(self) -> bytes:
        """The whole file, CRC included."""
        return self.body() + struct.pack("<I", self._crc)
