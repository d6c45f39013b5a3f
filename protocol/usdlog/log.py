"""A decoded uSD log: one numpy array per event field, and the record order."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import LogFieldError
from .schema import EventType


def records_by_event(record_event: np.ndarray, n_types: int) -> list[np.ndarray]:
    """Per event type, the indices of its records in file order: one sort for all types, so
    a log declaring thousands of types costs no pass over the records per type."""
    order = np.argsort(record_event, kind="stable")
    bounds = np.searchsorted(record_event[order], np.arange(n_types + 1)).tolist()
    return [order[a:b] for a, b in zip(bounds, bounds[1:])]


@dataclass
class Event:
    """All records of one event type, in file order.

    ``timestamp_raw`` is what the file holds (v1: u32 ms, v2: u64 us);
    ``timestamp_ms`` is the published decoder's unit (v2: us / 1000).
    """

    type: EventType
    timestamp_raw: np.ndarray
    timestamp_ms: np.ndarray
    fields: dict[str, np.ndarray]

    @property
    def name(self) -> str:
        return self.type.name

    def __len__(self) -> int:
        return len(self.timestamp_raw)

    def __getitem__(self, name: str) -> np.ndarray:
        """A field by name; ``"timestamp"`` gives milliseconds, as the published decoder. A field
        the header did not declare raises LogFieldError (a FormatError: one line, not a
        traceback, wherever a reader needs it)."""
        if name == "timestamp":
            return self.timestamp_ms
        try:
            return self.fields[name]
        except KeyError:
            raise LogFieldError(self.name, name) from None


@dataclass
class UsdLog:
    """A whole log file.

    ``record_event[k]`` is the index in ``event_types`` of the k-th record of
    the file, so records can be put back in file order or merged by time.
    ``crc_ok`` is None when the file has no CRC (logging was cut); then
    ``truncated`` is True. ``truncated`` is None when the four bytes after the
    last complete record are either a failing CRC or the start of a cut
    record. ``bytes_decoded`` is the offset just past the last complete record.
    ``skipped`` holds the ``(start, end)`` byte ranges of damage the decoder
    stepped over (records before and after each are kept; ``crc_ok`` is then
    False).
    """

    version: int
    event_types: tuple[EventType, ...]
    events: dict[str, Event]
    record_event: np.ndarray
    crc_ok: bool | None
    truncated: bool | None
    bytes_decoded: int
    size: int = field(default=0)
    skipped: tuple[tuple[int, int], ...] = ()

    def __getitem__(self, name: str) -> Event:
        return self.events[name]

    def __contains__(self, name: str) -> bool:
        return name in self.events and len(self.events[name]) > 0

    @property
    def ending(self) -> str:
        """How the file ends, in words: what a user needs to know before trusting it."""
        if self.skipped:
            stretches = ", ".join(f"{a}-{b}" for a, b in self.skipped)
            return (f"DAMAGED: {len(self.skipped)} unreadable stretch"
                    f"{'es' if len(self.skipped) > 1 else ''} skipped (bytes {stretches}), "
                    f"every readable record kept, CRC {'MISMATCH' if self.crc_ok is False else 'absent'}")
        if self.crc_ok:
            return "complete, CRC ok"
        if self.truncated is None:
            return ("CRC mismatch, or cut inside a record (the 4 trailing bytes "
                    "could be either)")
        if self.truncated:
            return "cut short (no CRC): every complete record kept"
        return "CRC MISMATCH"

    @property
    def record_count(self) -> int:
        return len(self.record_event)

    def summary(self) -> dict:
        """What the log holds: version, how it ends, and per event its fields, count, first and
        last time (ms) and mean rate (the ``lhlink decode --json`` document)."""
        events = {}
        for name, event in self.events.items():
            t = event.timestamp_ms
            span_s = (t[-1] - t[0]) / 1000 if len(t) > 1 else 0
            events[name] = {"fields": [f.name for f in event.type.fields], "count": len(event),
                            "t_first_ms": float(t[0]) if len(t) else None,
                            "t_last_ms": float(t[-1]) if len(t) else None,
                            "rate_hz": (len(t) - 1) / span_s if span_s > 0 else None}
        return {"version": self.version, "crc_ok": self.crc_ok, "truncated": self.truncated,
                "ending": self.ending, "bytes_decoded": self.bytes_decoded, "size": self.size,
                "skipped": [list(r) for r in self.skipped], "events": events}

    def slice_records(self, start: int, stop: int) -> "UsdLog":
        """Records ``start:stop`` in file order, as a complete log of their own."""
        keep = self.record_event[start:stop]
        n_types = len(self.event_types)
        before = np.bincount(self.record_event[:start], minlength=n_types).tolist()
        within = np.bincount(keep, minlength=n_types).tolist()
        events = {}
        for i, et in enumerate(self.event_types):
            sel = slice(before[i], before[i] + within[i])
            e = self.events[et.name]
            events[et.name] = Event(et, e.timestamp_raw[sel], e.timestamp_ms[sel],
                                    {k: v[sel] for k, v in e.fields.items()})
        return UsdLog(self.version, self.event_types, events, keep.copy(), None, False, 0)
