"""Write logs in the exact firmware format: header, packed records, CRC-32."""
from __future__ import annotations

import struct
import zlib
import os
from typing import Callable, Mapping, Sequence

import numpy as np

from .. import output
from .log import UsdLog, records_by_event
from .schema import EventType, encode_header


def dumps(log: UsdLog, *, with_crc: bool = True) -> bytes:
    """Encode a decoded (or built) log; a complete decoded log comes back byte for byte."""
    header = encode_header(log.version, log.event_types)
    sizes = np.array([et.record_size(log.version) for et in log.event_types], np.int64)
    rec_sizes = sizes[log.record_event.astype(np.int64)] if len(sizes) else np.zeros(0, np.int64)
    offsets = len(header) + np.concatenate([[0], np.cumsum(rec_sizes)[:-1]]).astype(np.int64)
    total = len(header) + int(rec_sizes.sum())
    out = np.zeros(total, np.uint8)
    out[:len(header)] = np.frombuffer(header, np.uint8)
    by_event = records_by_event(log.record_event.astype(np.int64), len(log.event_types))
    for et, records_at in zip(log.event_types, by_event):
        at = offsets[records_at]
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


def dump(log: UsdLog, path: str | os.PathLike, *, with_crc: bool = True,
         force: bool = False) -> None:
    """Write a log file (see :func:`dumps`), as :mod:`..output` writes every file."""
    output.write(path, dumps(log, with_crc=with_crc), force)


def encode_record(event_type: EventType, version: int, timestamp_raw: int,
                  values: Sequence[float | int]) -> bytes:
    """One record's bytes: event id, timestamp, the fields packed in header order."""
    return struct.pack(event_type.struct_format(version), event_type.id, timestamp_raw, *values)


class LogWriter:
    """Write a log as the deck does: the header at once, records as they come, the CRC last.

    ``sink(data)`` receives every byte written, in order (a file's ``write``);
    without one the writer keeps them, and :meth:`finish` returns the whole
    file. The running CRC covers exactly what went to the sink, so a writer
    that holds records back (the deck's ring buffer) encodes them with
    :meth:`record` and writes them later with :meth:`write`.
    """

    def __init__(self, version: int, event_types: Sequence[EventType],
                 sink: Callable[[bytes], object] | None = None):
        self.version = version
        self.types: Mapping[str, EventType] = {et.name: et for et in event_types}
        self._kept: bytearray | None = None
        if sink is None:
            self._kept = bytearray()
            sink = self._kept.extend
        self._sink = sink
        self._crc = 0
        self.write(encode_header(version, tuple(event_types)))

    def record(self, event: str, timestamp_raw: int, values: Sequence[float | int]) -> bytes:
        """One record of ``event``, encoded but not written."""
        return encode_record(self.types[event], self.version, timestamp_raw, values)

    def write(self, data: bytes) -> None:
        """Bytes that follow what was written so far (whole records, or a run of them)."""
        self._crc = zlib.crc32(data, self._crc)
        self._sink(data)

    def add(self, event: str, timestamp_raw: int, values: Sequence[float | int]) -> bytes:
        """Encode and write one record; returns its bytes."""
        data = self.record(event, timestamp_raw, values)
        self.write(data)
        return data

    def finish(self) -> bytes:
        """Write the CRC of everything before it. Returns the whole file when the writer keeps
        it (no sink), else the four CRC bytes."""
        trailer = struct.pack("<I", self._crc)
        self._sink(trailer)
        return bytes(self._kept) if self._kept is not None else trailer
