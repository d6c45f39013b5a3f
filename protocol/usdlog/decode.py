"""Decode a uSD log, vectorised per event type."""
from __future__ import annotations

import os
import zlib

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .log import Event, UsdLog, records_by_event
from .schema import parse_header
from .resync import Stamps, Stream, step_over
from .walk import BAD_ID, Walker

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
    False and ``truncated`` None (see :attr:`UsdLog.ending`). Damage in the
    record stream (an id no event has) does not lose the log: every record
    before it is kept, the walk resumes where records read back plausibly
    (see :mod:`.resync`), ``skipped`` lists the byte ranges stepped over and
    ``crc_ok`` is False. A bad header raises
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
    crc_at = len(data) - CRC_BYTES
    stop, reason, pos, skipped = _walk_around_damage(buf, first_record, size_by_id,
                                                     Stamps(data, version), crc_at)
    crc_ok: bool | None
    truncated: bool | None
    if stop == crc_at and crc_at >= first_record:
        crc_ok = zlib.crc32(memoryview(data)[:crc_at]) == int.from_bytes(data[crc_at:], "little")
        # four bytes that fail as a CRC but begin with a known event id may be a record cut short
        could_start = size_by_id[int(data[crc_at]) | int(data[crc_at + 1]) << 8] > 0
        truncated = None if not crc_ok and could_start and not skipped else False
    elif reason == BAD_ID:  # damage that no record after could be read back from
        crc_ok, truncated = False, False
    else:
        crc_ok, truncated = (False if skipped else None), True

    ids = buf[pos].astype(np.int64) | buf[pos + 1].astype(np.int64) << 8
    record_event = index_by_id[ids].astype(np.uint16)
    events, windows = {}, _Windows(buf)
    for et, at in zip(event_types, records_by_event(record_event, len(event_types))):
        events[et.name] = _decode_event(windows, pos[at], et, version)
    stop = int(pos[-1] + size_by_id[ids[-1]]) if len(pos) else first_record
    return UsdLog(version, event_types, events, record_event, crc_ok, truncated,
                  stop, len(data), tuple(skipped))


def _walk_around_damage(buf, start: int, size_by_id, stamps: Stamps, crc_at: int):
    """Walk the records, stepping over each damaged stretch to where records read back.

    Returns where the walk stopped and why, every record's offset, and the
    byte ranges stepped over.
    """
    stream = Stream(buf, size_by_id, stamps, (crc_at, len(buf)))
    walker = Walker(buf, start, size_by_id)
    pieces: list[np.ndarray] = []
    skipped: list[tuple[int, int]] = []
    trusted_us: int | None = None
    while True:
        walk = walker.walk(start)
        positions = walk.positions
        if walk.reason != BAD_ID or walk.stop == crc_at:  # an unknown id there is the CRC
            pieces.append(positions)
            return walk.stop, walk.reason, np.concatenate(pieces), skipped
        keep, resume = step_over(stream, positions, walk.stop, trusted_us)
        pieces.append(positions[:keep])
        if keep:
            trusted_us = stamps.at(int(positions[keep - 1]))
        damaged_from = (int(positions[keep - 1]) + stream.size(int(positions[keep - 1]))
                        if keep else start)
        skipped.append((damaged_from, len(buf) if resume is None else resume))
        if resume is None:
            return walk.stop, BAD_ID, np.concatenate(pieces), skipped
        start = resume


class _Windows:
    """Every run of ``size`` bytes of the file as a row, one view per record size (making one
    per event type would cost more than decoding a small event)."""

    def __init__(self, buf: np.ndarray):
        self.buf = buf
        self.views: dict[int, np.ndarray] = {}

    def rows(self, pos: np.ndarray, size: int) -> np.ndarray:
        if size not in self.views:
            self.views[size] = sliding_window_view(self.buf, size)
        return self.views[size][pos]


def _decode_event(windows: _Windows, pos: np.ndarray, et, version: int) -> Event:
    dtype = et.record_dtype(version)
    if len(pos):
        records = np.ascontiguousarray(windows.rows(pos, dtype.itemsize)).view(dtype).reshape(-1)
    else:
        records = np.zeros(0, dtype)
    # fields stay strided views into the record array: copying them costs more than it saves
    raw = records["timestamp"]
    ms = raw / 1000.0 if version == 2 else raw.astype(np.float64)
    fields = {f.name: records[f"f{i}"] for i, f in enumerate(et.fields)}
    return Event(et, raw, ms, fields)
