"""Find the records again after damage in a log's record stream.

A record has no length or sync word, only its event id, so one damaged id
byte derails the walk: it stops on an id no event has, sometimes a few records
later, after reading a record of the wrong type and size and misframed ones
after it. The bytes after the damage are still records, and the walk can pick
them up again: the first offset from which a run of records reads back
plausibly (known ids, records that fit, timestamps going on from the last
trusted record) and goes on past where the derailed walk stopped. Timestamps
in file order never go back by more than a fraction of a millisecond (events
are queued from several tasks), so a misframed record, whose "timestamp" is
four or eight arbitrary bytes, is almost never plausible.
"""
from __future__ import annotations

import numpy as np

RUN = 8  # records that must read back plausibly from a resume point
SUSPECT = 16  # records before the stop that may belong to the derailed walk
BACKWARD_US = 5_000  # how far timestamps may go back in file order (real logs: 0.15 ms)
MAX_GAP_US = 60_000_000  # how far the first record after damage may be from the last before
FIRST_WINDOW = 4096  # bytes searched first for a resume point


class Stamps:
    """Read the timestamp of a record at any offset, in microseconds."""

    def __init__(self, data: bytes, version: int):
        self.data = data
        self.width, self.scale = (8, 1) if version == 2 else (4, 1000)

    def at(self, pos: int) -> int:
        return int.from_bytes(self.data[pos + 2:pos + 2 + self.width], "little") * self.scale


class Stream:
    """The record bytes with the event sizes: what the resync needs to read records."""

    def __init__(self, buf: np.ndarray, size_by_id: np.ndarray, stamps: Stamps,
                 ends: tuple[int, ...]):
        self.buf, self.size_by_id, self.stamps, self.ends = buf, size_by_id, stamps, ends
        self.sizes = set(size_by_id[size_by_id > 0].tolist())

    def size(self, pos: int) -> int:
        """The record size at ``pos``; 0 for an unknown id or a record past the end."""
        if pos + 1 >= len(self.buf):
            return 0
        size = int(self.size_by_id[int(self.buf[pos]) | int(self.buf[pos + 1]) << 8])
        return size if pos + size <= len(self.buf) else 0


def step_over(stream: Stream, positions: np.ndarray, stop: int,
              trusted_us: int | None) -> tuple[int, int | None]:
    """Where a walk that stopped on an unknown id at ``stop`` can go on.

    ``positions`` are the records the walk found before ``stop``;
    ``trusted_us`` the timestamp of the last record before them known good.
    Returns how many of ``positions`` to keep and the offset to resume at
    (None: nothing after the damage reads back).
    """
    suspect = max(0, len(positions) - SUSPECT)
    if suspect:
        trusted_us = stream.stamps.at(int(positions[suspect - 1]))
    search_from = int(positions[suspect]) + 1 if len(positions) else stop + 1
    resume = _resume_point(stream, search_from, stop, trusted_us)
    resume_us = None if resume is None else stream.stamps.at(resume)
    keep, high = suspect, trusted_us
    for j in range(suspect, len(positions)):
        p = int(positions[j])
        t = stream.stamps.at(p)
        if (resume is not None and p + stream.size(p) > resume) or \
                (high is not None and t < high - BACKWARD_US) or \
                (resume_us is not None and t > resume_us + BACKWARD_US):
            break
        keep, high = j + 1, t if high is None else max(high, t)
    if keep > suspect and resume is not None:
        # the last record kept must end where the next readable thing starts: at the
        # resume point, or at the stop when the gap from there is one record
        last = int(positions[keep - 1])
        end = last + stream.size(last)
        if end != resume and not (end == stop and resume - stop in stream.sizes):
            keep -= 1
    return keep, resume


def _resume_point(stream: Stream, start: int, stop: int, trusted_us: int | None) -> int | None:
    """The first offset from ``start`` on where records read back, looked for in windows
    that double in size: the time goes with how far the resume point is, not the file."""
    buf = stream.buf
    n = len(buf)
    window = FIRST_WINDOW
    while start + 1 < n:
        end = min(start + window, n - 1)  # ids at [start, end) read bytes up to end
        ids = buf[start:end].astype(np.int64) | buf[start + 1:end + 1].astype(np.int64) << 8
        for at in (np.flatnonzero(stream.size_by_id[ids] > 0) + start).tolist():
            if _reads_on(stream, at, stop, trusted_us):
                return at
        start, window = end, window * 2
    return None


def _reads_on(stream: Stream, at: int, stop: int, trusted_us: int | None) -> bool:
    """Records from ``at`` read back plausibly for RUN records and past ``stop``."""
    floor = None if trusted_us is None else trusted_us - BACKWARD_US
    count = 0
    while True:
        if at in stream.ends and count:
            return True
        if count >= RUN and at > stop:
            return True
        size = stream.size(at)
        if size == 0:
            return False
        t = stream.stamps.at(at)
        if floor is not None and t < floor:
            return False
        if count == 0 and trusted_us is not None and t > trusted_us + MAX_GAP_US:
            return False
        floor = t - BACKWARD_US if floor is None else max(floor, t - BACKWARD_US)
        count, at = count + 1, at + size
