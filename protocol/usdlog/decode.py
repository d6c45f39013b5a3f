"""Decode a uSD log, vectorised per event type."""
from __future__ import annotations

import os
import zlib

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..errors import LogFormatError
from .log import Event, UsdLog
from .schema import parse_header
from .walk import BAD_ID, find_records

CRC_BYTES = 4


def load(path: str | os.PathLike) -> UsdLog:
    """Read and decode a log file (see :func:`loads`)."""
    with open(path, "rb") as f:
        return loads(f.read())


def loads(data: bytes | bytearray | memoryview) -> UsdLog:
    """Decode a log from its bytes.

    A log cut short (no CRC, or a last record incomplete) yields every complete
    record with ``truncated`` set; a CRC mismatch sets ``crc_ok`` False. When
    exactly four bytes follow the last complete record and fail as a CRC while
    they could start a record, the two cannot be told apart: ``crc_ok`` is
    False and ``truncated`` None (see :attr:`UsdLog.ending`). A bad
    header or an unknown event id in the record stream raises
    :class:`~lhlink.protocol.errors.LogFormatError` naming the byte offset.
    """
    if isinstance(data, (str, os.PathLike)):
        raise TypeError("loads() takes the log's bytes; load() takes a path")
    data = bytes(data)
    version, event_types, first_record = parse_header(data)
    buf = np.frombuffer(data, np.uint8)

    size_by_id = np.zeros(65536, np.int64)
    index_by_id = np.zeros(65536, np.int64)
    for i, et in enumerate(event_types):
        size_by_id[et.id] = et.record_size(version)
        index_by_id[et.id] = i
    walk = find_records(buf, first_record, size_by_id)

    crc_at = len(data) - CRC_BYTES
    if walk.stop == crc_at and crc_at >= first_record:
        crc_ok = zlib.crc32(memoryview(data)[:crc_at]) == int.from_bytes(data[crc_at:], "little")
        # four bytes that fail as a CRC but begin with a known event id may be a record cut short
        could_start = size_by_id[int(data[crc_at]) | int(data[crc_at + 1]) << 8] > 0
        truncated = None if not crc_ok and could_start else False
    elif walk.reason == BAD_ID:
        event_id = int(buf[walk.stop]) | int(buf[walk.stop + 1]) << 8
        raise LogFormatError(f"unknown event id {event_id}", walk.stop)
    else:
        crc_ok, truncated = None, True

    pos = walk.positions
    ids = buf[pos].astype(np.int64) | buf[pos + 1].astype(np.int64) << 8
    record_event = index_by_id[ids].astype(np.uint16)
    events = {}
    for i, et in enumerate(event_types):
        events[et.name] = _decode_event(buf, pos[record_event == i], et, version)
    return UsdLog(version, event_types, events, record_event, crc_ok, truncated,
                  walk.stop, len(data))


def _decode_event(buf: np.ndarray, pos: np.ndarray, et, version: int) -> Event:
    dtype = et.record_dtype(version)
    if len(pos):
        rows = sliding_window_view(buf, dtype.itemsize)[pos]
        records = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    else:
        records = np.zeros(0, dtype)
    # fields stay strided views into the record array: copying them costs more than it saves
    raw = records["timestamp"]
    ms = raw / 1000.0 if version == 2 else raw.astype(np.float64)
    fields = {f.name: records[f"f{i}"] for i, f in enumerate(et.fields)}
    return Event(et, raw, ms, fields)
