"""Mutated and truncated logs: nothing escapes but the package's own error.

Bounded and seeded. Whatever decodes must re-encode to exactly the bytes it
claims to have decoded (less the damaged stretches it says it skipped), so a
mutation can never be silently misread as a different record stream.
"""
from __future__ import annotations

import numpy as np
import pytest

from support import DATASET, FIXTURES, smallest_log
from lhlink.protocol.errors import LogFormatError
from lhlink.protocol.usdlog import dumps, loads

CASES = 3000
HEAD_BYTES = 12_000


def _base_logs() -> list[tuple[str, bytes]]:
    bases = [("fixture", (FIXTURES / "sample_log").read_bytes())]
    if DATASET is not None:
        real = smallest_log()
        data = real.read_bytes()
        bases.append(("head", data[:HEAD_BYTES]))  # a real log cut short
        log = loads(data)
        last = log.slice_records(log.record_count - 500, log.record_count)
        bases.append(("tail", dumps(last)))  # the real log's last records, with a CRC
    return bases


def _mutate(data: bytes, rng: np.random.Generator) -> bytes:
    buf = bytearray(data)
    kind = rng.integers(5)
    if kind == 0:  # flip a few bytes anywhere
        for at in rng.integers(0, len(buf), rng.integers(1, 9)):
            buf[at] ^= int(rng.integers(1, 256))
    elif kind == 1:  # cut anywhere
        del buf[int(rng.integers(0, len(buf))):]
    elif kind == 2:  # damage the header
        for at in rng.integers(0, min(len(buf), 400), rng.integers(1, 4)):
            buf[at] = int(rng.integers(0, 256))
    elif kind == 3:  # insert or delete a run of bytes
        at = int(rng.integers(0, len(buf)))
        if rng.integers(2):
            buf[at:at] = rng.integers(0, 256, int(rng.integers(1, 30))).astype(np.uint8).tobytes()
        else:
            del buf[at:at + int(rng.integers(1, 30))]
    else:  # random garbage after a valid header
        buf[300:] = rng.integers(0, 256, len(buf) - 300).astype(np.uint8).tobytes()
    return bytes(buf)


def _without(data: bytes, skipped) -> bytes:
    """The bytes the decoder read as records: all but the damaged stretches it stepped over."""
    kept, at = [], 0
    for start, end in skipped:
        kept.append(data[at:start])
        at = end
    return b"".join(kept) + data[at:]


@pytest.mark.parametrize("name, base", _base_logs(), ids=lambda v: v if isinstance(v, str) else "")
def test_fuzzed_logs_raise_only_log_format_errors(name, base):
    rng = np.random.default_rng(2024)
    decoded = errors = 0
    for _ in range(CASES // len(_base_logs())):
        data = _mutate(base, rng)
        try:
            log = loads(data)
        except LogFormatError as e:
            assert 0 <= e.offset <= len(data)
            errors += 1
            continue
        decoded += 1
        assert log.bytes_decoded <= len(data)
        assert dumps(log, with_crc=False) == _without(data[:log.bytes_decoded], log.skipped)
    assert decoded and errors  # both paths were exercised
