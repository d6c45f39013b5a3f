"""uSD log codec: property tests on random schemas, and the real logs as an oracle."""
from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import DATASET, FIXTURES, dataset_logs, log_id, smallest_log
from lhlink.protocol.errors import LogFormatError
from lhlink.protocol.usdlog import (FIXED_FREQUENCY_ID, TYPE_DTYPES, EventType, Field, LogWriter,
                                    dumps, encode_header, load, loads)
import usdlog_oracle

VALUES = {
    "B": st.integers(0, 255), "b": st.integers(-128, 127),
    "H": st.integers(0, 2**16 - 1), "h": st.integers(-2**15, 2**15 - 1),
    "I": st.integers(0, 2**32 - 1), "i": st.integers(-2**31, 2**31 - 1),
    "f": st.floats(width=32), "e": st.floats(width=16),
}
NAMES = st.text("abcdefghijklmnopqrstuvwxyz.ABCXYZ_0123456789", min_size=1, max_size=12)


@st.composite
def schemas(draw):
    n_types = draw(st.integers(1, 5))
    ids = draw(st.lists(st.sampled_from([0, 1, 2, 3, 7, 255, 256, 0x1234, FIXED_FREQUENCY_ID]),
                        min_size=n_types, max_size=n_types, unique=True))
    names = draw(st.lists(NAMES, min_size=n_types, max_size=n_types, unique=True))
    types = []
    for event_id, name in zip(ids, names):
        field_names = draw(st.lists(NAMES, max_size=6, unique=True))
        letters = [draw(st.sampled_from(sorted(TYPE_DTYPES))) for _ in field_names]
        types.append(EventType(event_id, name, tuple(map(Field, field_names, letters))))
    return draw(st.sampled_from([1, 2])), tuple(types)


@st.composite
def logs(draw):
    version, types = draw(schemas())
    stamp = st.integers(0, 2**32 - 1 if version == 1 else 2**64 - 1)
    records = []
    for _ in range(draw(st.integers(0, 40))):
        et = draw(st.sampled_from(types))
        records.append((et, draw(stamp), [draw(VALUES[f.type]) for f in et.fields]))
    return version, types, records


def write(version, types, records) -> bytes:
    writer = LogWriter(version, types)
    for et, ts, values in records:
        writer.add(et.name, ts, values)
    return writer.finish()


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@settings(max_examples=300, deadline=None)
@given(logs())
def test_encode_then_decode_is_identity(case):
    version, types, records = case
    data = write(version, types, records)
    log = loads(data)
    assert (log.version, log.event_types, log.crc_ok, log.truncated) == (version, types, True, False)
    assert [log.event_types[i] for i in log.record_event] == [r[0] for r in records]
    for et in types:
        mine = [r for r in records if r[0] is et]
        event = log[et.name]
        assert event.timestamp_raw.tolist() == [r[1] for r in mine]
        for j, f in enumerate(et.fields):
            expected = np.array([r[2][j] for r in mine], dtype=f.dtype)
            assert same_bits(event.fields[f.name], expected)
    assert dumps(log) == data


@settings(max_examples=100, deadline=None)
@given(logs(), st.data())
def test_every_prefix_yields_its_complete_records(case, data):
    version, types, records = case
    full = write(version, types, records)
    header = len(encode_header(version, types))
    cut = data.draw(st.integers(header, len(full) - 1))
    log = loads(full[:cut])
    sizes = [r[0].record_size(version) for r in records]
    complete = int(np.searchsorted(np.cumsum(sizes) + header, cut, side="right"))
    assert log.record_count == complete
    # cut 4 bytes after a record boundary: a failing CRC, or (known id first) a cut record
    assert log.truncated is True or log.crc_ok is False
    assert log.crc_ok is not True or cut == len(full) - 4 and not records


def _four_trailing_bytes(first_id: int) -> bytes:
    et = EventType(1, "ev", (Field("x", "f"),))
    writer = LogWriter(2, (et,))
    writer.add("ev", 10, [1.0])
    return writer.finish()[:-4] + struct.pack("<H", first_id) + b"\x00\x00"


def test_four_bytes_that_may_be_a_cut_record_are_not_called_complete(capsys, tmp_path):
    from lhlink.cli.main import main
    ambiguous = loads(_four_trailing_bytes(1))  # could be a CRC or the start of a record of id 1
    assert (ambiguous.crc_ok, ambiguous.truncated, ambiguous.record_count) == (False, None, 1)
    assert "CRC mismatch, or cut inside a record" in ambiguous.ending
    plain = loads(_four_trailing_bytes(7))  # no record starts with id 7: only a bad CRC
    assert (plain.crc_ok, plain.truncated) == (False, False) and plain.ending == "CRC MISMATCH"
    path = tmp_path / "log00"
    path.write_bytes(_four_trailing_bytes(1))
    assert main(["decode", str(path)]) == 0
    assert "CRC mismatch, or cut inside a record" in capsys.readouterr().out.splitlines()[0]
    assert main(["decode", str(path), "--json"]) == 0
    info = __import__("json").loads(capsys.readouterr().out)
    assert info["truncated"] is None and info["crc_ok"] is False


def test_crc_mismatch_is_reported_not_hidden():
    data = bytearray((FIXTURES / "sample_log").read_bytes())
    data[-1] ^= 0xFF
    log = loads(bytes(data))
    assert log.crc_ok is False and not log.truncated
    assert log.record_count == load(FIXTURES / "sample_log").record_count


@pytest.mark.parametrize("mutate, offset, words", [
    (lambda d: b"\xbd" + d[1:], 0, "bad magic"),
    (lambda d: d[:1] + struct.pack("<H", 3) + d[3:], 1, "unknown log version 3"),
    (lambda d: d[:4], 4, "too short"),
])
def test_bad_header_names_offset(mutate, offset, words):
    data = (FIXTURES / "sample_log").read_bytes()
    with pytest.raises(LogFormatError) as e:
        loads(mutate(data))
    assert e.value.offset == offset and words in str(e.value)


def test_impossible_variable_type_names_offset():
    et = EventType(1, "ev", (Field("x", "f"),))
    data = bytearray(encode_header(2, (et,)))
    at = data.index(b"x(f)")
    data[at + 2] = ord("q")
    with pytest.raises(LogFormatError, match="bad variable spec") as e:
        loads(bytes(data))
    assert e.value.offset == at


def test_an_unknown_event_id_in_the_stream_costs_only_its_record():
    et = EventType(1, "ev", (Field("x", "f"),))
    writer = LogWriter(2, (et,))
    first = len(encode_header(2, (et,)))
    for k in range(20):
        writer.add("ev", 10 * k, [float(k)])
    data = bytearray(writer.finish())
    second = first + et.record_size(2)
    data[second:second + 2] = struct.pack("<H", 9)
    log = loads(bytes(data))
    assert log["ev"]["x"].tolist() == [0.0] + [float(k) for k in range(2, 20)]
    assert log.skipped == ((second, second + et.record_size(2)),)
    assert log.crc_ok is False and log.truncated is False
    assert log.ending.startswith("DAMAGED: 1 unreadable stretch skipped")


def _record_starts(log, data: bytes) -> np.ndarray:
    sizes = np.array([et.record_size(log.version) for et in log.event_types])[log.record_event]
    return len(data) - 4 - sizes.sum() + np.cumsum(sizes) - sizes, sizes


def _damaged_id_logs():
    """Per seeded case: a log whose one record's id was damaged into an id no event has."""
    bases = [FIXTURES / "sample_log"] + ([smallest_log()] if DATASET else [])
    rng = np.random.default_rng(7)
    for path in bases:
        data = path.read_bytes()
        log = loads(data)
        known = {et.id for et in log.event_types}
        starts, sizes = _record_starts(log, data)
        for k in rng.choice(log.record_count, min(40, log.record_count), replace=False):
            damaged = bytearray(data)
            at = int(starts[k]) + int(rng.integers(2))
            while (damaged[int(starts[k])] | damaged[int(starts[k]) + 1] << 8) in known:
                damaged[at] = int(rng.integers(256))
            yield path.name, bytes(damaged), data[:starts[k]] + data[starts[k] + sizes[k]:-4]


def test_a_damaged_id_loses_that_record_and_keeps_every_other():
    """The log's records before and after the damage read back exactly (the original file,
    less the damaged record, is the reference), and the damage is reported, not hidden."""
    cases = 0
    for name, damaged, expected in _damaged_id_logs():
        log = loads(damaged)
        assert dumps(log, with_crc=False) == expected, name
        assert log.crc_ok is False and len(log.skipped) == 1
        cases += 1
    assert cases >= 20


def test_damage_that_nothing_after_reads_back_keeps_what_came_before():
    data = (FIXTURES / "sample_log").read_bytes()
    log = loads(data)
    starts, _ = _record_starts(log, data)
    cut_at = int(starts[log.record_count // 2])
    damaged = data[:cut_at] + b"\xee" * (len(data) - cut_at)
    after = loads(damaged)
    assert after.record_count == log.record_count // 2
    assert after.skipped == ((cut_at, len(damaged)),) and after.crc_ok is False


def test_version_1_stamps_are_milliseconds():
    et = EventType(5, "tick", (Field("n", "H"),))
    writer = LogWriter(1, (et,))
    writer.add("tick", 1234, [7])
    log = loads(writer.finish())
    assert log["tick"].timestamp_raw.dtype == np.uint32
    assert log["tick"]["timestamp"].tolist() == [1234.0]


@pytest.mark.dataset
@pytest.mark.parametrize("path", dataset_logs(), ids=log_id)
def test_dataset_log_matches_oracle_and_reencodes(path):
    data = path.read_bytes()
    log = loads(data)
    ref = usdlog_oracle.read(data)
    assert log.crc_ok is True and not log.truncated and log.bytes_decoded == len(data) - 4
    assert [log.event_types[i].name for i in log.record_event] == ref["order"]
    for name, columns in ref["events"].items():
        event = log[name]
        assert event.timestamp_raw.tolist() == columns["timestamp_raw"].tolist()
        assert np.array_equal(event["timestamp"], columns["timestamp"])
        for field, values in columns.items():
            if field.startswith("timestamp"):
                continue
            assert np.array_equal(event[field], values, equal_nan=True), (name, field)
    assert dumps(log) == data


@pytest.mark.dataset
def test_dataset_log_prefixes_keep_every_complete_record():
    path = smallest_log()
    data = path.read_bytes()
    rng = np.random.default_rng(1)
    full = loads(data)
    sizes = np.array([et.record_size(2) for et in full.event_types])[full.record_event]
    ends = len(data) - 4 - sizes[::-1].cumsum()[::-1] + sizes
    for cut in rng.integers(len(data) // 2, len(data) - 4, 20):
        log = loads(data[:cut])
        assert log.record_count == int((ends <= cut).sum())
        assert zlib.crc32(data[:log.bytes_decoded]) == zlib.crc32(dumps(log, with_crc=False))
