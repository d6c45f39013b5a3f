"""Find where every record of a uSD log starts, without a Python loop per record.

Records have no length field: the start of record k+1 is known only after the
event id of record k is read, so the walk looks inherently sequential. It is
made fast by cutting the record stream into fixed-size blocks:

1. *Speculate*: in each block, start a chain at a plausible record start
   (see :func:`_guess_starts`) and walk all blocks in lockstep, one numpy
   step per record *depth* within a block, not per record.
2. *Repair*, one block after the other: the true chain enters block b where
   it left block b-1. Walk it record by record until it lands on a position
   of block b's speculative chain (from there on both chains are the same:
   take the speculative records whole) or leaves the block. Chains started at
   a wrong offset re-synchronise within a few records, so this usually stops
   at once, at the block's first record.

The result is exactly the sequential walk's. The speculation is made once
per file (:class:`Walker`), so walking on from each damaged stretch (see
:mod:`.resync`) repairs only the blocks it crosses: the time stays linear in
the file's size whatever its damage, and a stream that never re-synchronises
(every record the same size, ids everywhere) costs one plain walk.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BLOCK_BYTES = 2048
WARMUP = 512

END, PARTIAL, BAD_ID = "end", "partial", "bad_id"
_EXITED, _DIED = 0, 1


@dataclass(frozen=True)
class Walk:
    positions: np.ndarray  # int64 offsets of complete records, ascending
    stop: int  # offset where the walk stopped
    reason: str  # END (stop == len), PARTIAL (last record cut short) or BAD_ID


class _Stream:
    """The bytes and the id -> record size table, with one vectorised step."""

    def __init__(self, buf: np.ndarray, size_by_id: np.ndarray):
        self.n = len(buf)
        # two bytes of padding so an id can be read at any offset < n
        self.buf = np.concatenate([buf, np.zeros(2, np.uint8)])
        # an unknown id "takes" more bytes than the file has: one bound check covers both
        self.size = np.where(size_by_id > 0, size_by_id, self.n + 1).astype(np.intp)

    def step(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Next offsets, and whether the record at each offset is complete and known."""
        ids = self.buf[pos].astype(np.intp) | (self.buf[pos + 1].astype(np.intp) << 8)
        nxt = pos + self.size[ids]
        return nxt, nxt <= self.n


def find_records(buf: np.ndarray, start: int, size_by_id: np.ndarray) -> Walk:
    """Walk records from ``start``; ``size_by_id[id]`` is a record's size, 0 if unknown."""
    return Walker(buf, start, size_by_id).walk(start)


class Walker:
    """The speculative chains of one record stream (from ``first`` on), to walk from any offset."""

    def __init__(self, buf: np.ndarray, first: int, size_by_id: np.ndarray):
        self.stream = stream = _Stream(buf, size_by_id)
        self.first, self.size_by_id = first, size_by_id
        known = size_by_id > 0
        self.min_size = int(size_by_id[known].min()) if known.any() else 1
        block_start = np.arange(first, stream.n, BLOCK_BYTES, dtype=np.int64)
        self.block_end = np.minimum(block_start + BLOCK_BYTES, stream.n)
        max_steps = BLOCK_BYTES // self.min_size + 2
        self.guess = _guess_starts(stream, block_start) if len(block_start) else block_start
        self.spec = _lockstep(stream, self.guess, self.block_end, max_steps)
        # the repair reads single records: Python ints index faster than numpy scalars
        self._bytes = stream.buf.data  # a memoryview: its items are Python ints
        self._sizes = stream.size.tolist()
        self._ends, self._guesses = self.block_end.tolist(), self.guess.tolist()
        self._finals, self._dead = self.spec.final.tolist(), (self.spec.status == _DIED).tolist()

    def walk(self, start: int) -> Walk:
        """The records from ``start`` (a record start at or after ``first``) to where they stop."""
        n = self.stream.n
        own: list[int] = []  # records walked one by one
        joined: list[tuple[int, int]] = []  # (block, step) where a speculative chain was joined
        p, died = start, False
        while p < n and not died:
            p, died = self._through_block(p, own, joined)
        positions = np.array(own, np.int64)
        if joined:
            blocks, steps = np.array(joined).T
            depth = np.arange(self.spec.rows.shape[1])
            taken = (depth >= steps[:, None]) & (depth < self.spec.count[blocks][:, None])
            positions = np.sort(np.concatenate([positions, self.spec.rows[blocks][taken]]))
        if not died:
            return Walk(positions, p, END)
        event_id = self._bytes[p] | self._bytes[p + 1] << 8
        # fewer bytes left than any record takes: a record cut short, whatever its id reads as
        reason = PARTIAL if n - p < self.min_size or self.size_by_id[event_id] > 0 else BAD_ID
        return Walk(positions, p, reason)

    def _through_block(self, p: int, own: list[int],
                       joined: list[tuple[int, int]]) -> tuple[int, bool]:
        """Walk on from ``p`` to where the chain leaves p's block (or dies there): record by
        record until it lands on the block's speculative chain, which it then follows."""
        b = (p - self.first) // BLOCK_BYTES
        end, guess = self._ends[b], self._guesses[b]
        data, sizes, n = self._bytes, self._sizes, self.stream.n
        chain: dict[int, int] | None = None  # the speculative chain's offsets: their steps
        while p < end:
            step = 0 if p == guess else None
            if step is None and chain is None:  # off the guess: look the chain up from now on
                rows = self.spec.rows[b, :self.spec.count[b]].tolist()
                chain = dict(zip(rows, range(len(rows))))
            if step is None and chain is not None:
                step = chain.get(p)
            if step is not None:
                joined.append((b, step))
                return self._finals[b], self._dead[b]
            nxt = p + sizes[data[p] | data[p + 1] << 8]
            if nxt > n:
                return p, True
            own.append(p)
            p = nxt
        return p, False


def _guess_starts(stream: _Stream, block_start: np.ndarray) -> np.ndarray:
    """Per block, a likely record start: where a chain begun WARMUP bytes earlier enters it.

    The warm-up chain steps one byte on when it meets an impossible record, so
    it almost always falls into step with the real records before the block
    starts. Block 0 starts at the true first record.
    """
    guess = np.maximum(block_start - WARMUP, block_start[0])
    guess[0] = block_start[0]
    idx = np.arange(1, len(guess))
    while len(idx):
        p = guess[idx]
        nxt, ok = stream.step(p)
        guess[idx] = np.where(ok, nxt, p + 1)
        idx = idx[guess[idx] < block_start[idx]]
    return guess


@dataclass
class _Chains:
    rows: np.ndarray  # [chain, step] record offsets, valid for step < count
    count: np.ndarray  # records each chain walked
    final: np.ndarray  # offset where each chain stopped
    status: np.ndarray  # _EXITED or _DIED


def _lockstep(stream: _Stream, pos: np.ndarray, limit: np.ndarray, max_steps: int) -> _Chains:
    """Advance every chain one record per step until it leaves its block or dies."""
    final = pos.copy()
    count = np.zeros(len(pos), np.int64)
    rows = np.empty((len(pos), max_steps), np.int64)  # only [c, :count[c]] is ever read
    status = np.full(len(pos), _EXITED)
    idx = np.flatnonzero(pos < limit)
    for step in range(max_steps):
        if not len(idx):
            break
        p = final[idx]
        nxt, ok = stream.step(p)
        status[idx[~ok]] = _DIED
        idx, p, nxt = idx[ok], p[ok], nxt[ok]
        rows[idx, step] = p
        count[idx] += 1
        final[idx] = nxt
        idx = idx[nxt < limit[idx]]
    return _Chains(rows, count, final, status)
