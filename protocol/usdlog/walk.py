"""Find where every record of a uSD log starts, without a Python loop per record.

Records have no length field: the start of record k+1 is known only after the
event id of record k is read, so the walk looks inherently sequential. It is
made parallel by cutting the record stream into fixed-size blocks:

1. *Speculate*: in each block, start a chain at a plausible record start
   (see :func:`_guess_starts`) and walk all blocks in lockstep, one numpy
   step per record *depth* within a block, not per record.
2. *Repair*: the true chain enters block b where it left block b-1. Walk from
   that entry until it lands on a position of block b's speculative chain
   (from there on both chains are the same) or leaves the block. Chains
   started at a wrong offset re-synchronise within a few records, so this
   usually stops at once.
3. Repeat the repair until every block's entry equals its predecessor's exit.
   At that fixed point the positions are exactly the sequential walk's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BLOCK_BYTES = 2048
WARMUP = 512

END, PARTIAL, BAD_ID = "end", "partial", "bad_id"
_EXITED, _DIED, _MERGED = 0, 1, 2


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
    stream = _Stream(buf, size_by_id)
    n = stream.n
    if start >= n:
        return Walk(np.zeros(0, np.int64), start, END)
    min_size = int(size_by_id[size_by_id > 0].min()) if (size_by_id > 0).any() else 1
    block_start = np.arange(start, n, BLOCK_BYTES, dtype=np.int64)
    block_end = np.minimum(block_start + BLOCK_BYTES, n)
    max_steps = BLOCK_BYTES // min_size + 2

    guess = _guess_starts(stream, block_start)
    spec = _lockstep(stream, guess, block_end, max_steps)
    step = np.arange(max_steps)
    spec_flat = spec.rows[step < spec.count[:, None]]  # block-major, so ascending

    def entries_after(final: np.ndarray, died: np.ndarray) -> np.ndarray:
        # a block entered from a dead chain is not reached that way: guess again
        entry = guess.copy()
        entry[1:] = np.where(died[:-1], guess[1:], final[:-1])
        entry[0] = start
        return entry

    entry = entries_after(spec.final, spec.status == _DIED)
    while True:
        rep = _lockstep(stream, entry, block_end, max_steps, spec_flat)
        # where each block's chain from its entry leaves it, and whether it died inside
        merged = rep.status == _MERGED
        died = np.where(merged, spec.status == _DIED, rep.status == _DIED)
        final = np.where(merged, spec.final, rep.final)
        new_entry = entries_after(final, died)
        first_dead = int(np.argmax(died)) if died.any() else len(died)
        # consistent up to the first death: later blocks are unreachable
        if np.array_equal(new_entry[:first_dead + 1], entry[:first_dead + 1]):
            break
        entry = new_entry

    last = min(first_dead, len(block_start) - 1)
    reach = np.arange(len(block_start)) <= last
    # each reached block: its own repair records, then the speculative chain from the merge on
    walked = np.flatnonzero(reach & (rep.count > 0))
    own = rep.rows[walked][step < rep.count[walked][:, None]]
    # flat indices [first, cut) of each block's speculative records are not on the true chain
    first = np.cumsum(spec.count) - spec.count
    cut = first + spec.count
    merge_at = np.flatnonzero(merged & reach)
    cut[merge_at] = np.searchsorted(spec_flat, rep.final[merge_at])
    edges = np.zeros(len(spec_flat) + 1, np.int64)
    np.add.at(edges, first, 1)
    np.add.at(edges, cut, -1)
    kept = spec_flat[np.cumsum(edges[:-1]) == 0]
    positions = np.sort(np.concatenate([own, kept]), kind="stable")
    stop = int(final[last])
    if not died[last]:
        return Walk(positions, stop, END)
    event_id = int(buf[stop]) | int(stream.buf[stop + 1]) << 8
    # fewer bytes left than any record takes: a record cut short, whatever its id reads as
    reason = PARTIAL if n - stop < min_size or size_by_id[event_id] > 0 else BAD_ID
    return Walk(positions, stop, reason)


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
    final: np.ndarray  # offset where each chain stopped (for _MERGED: where it merged)
    status: np.ndarray  # _EXITED, _DIED or _MERGED


def _lockstep(stream: _Stream, pos: np.ndarray, limit: np.ndarray, max_steps: int,
              merge_into: np.ndarray | None = None) -> _Chains:
    """Advance every chain one record per step until it leaves its block, dies or merges.

    ``merge_into`` is an ascending array of offsets: a chain that lands on one
    stops there as merged.
    """
    final = pos.copy()
    count = np.zeros(len(pos), np.int64)
    rows = np.empty((len(pos), max_steps), np.int64)  # only [c, :count[c]] is ever read
    status = np.full(len(pos), _EXITED)
    idx = np.flatnonzero(pos < limit)
    for step in range(max_steps):
        p = final[idx]
        if merge_into is not None and len(merge_into) and len(idx):
            j = np.minimum(np.searchsorted(merge_into, p), len(merge_into) - 1)
            hit = merge_into[j] == p
            status[idx[hit]] = _MERGED
            idx, p = idx[~hit], p[~hit]
        if not len(idx):
            break
        nxt, ok = stream.step(p)
        status[idx[~ok]] = _DIED
        idx, p, nxt = idx[ok], p[ok], nxt[ok]
        rows[idx, step] = p
        count[idx] += 1
        final[idx] = nxt
        idx = idx[nxt < limit[idx]]
    return _Chains(rows, count, final, status)
