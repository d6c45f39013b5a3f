"""config.txt: parse, write, round-trip the shared configs, and report what the deck would skip."""
from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from support import dataset_file
from lhlink.protocol.errors import ConfigFormatError
from lhlink.protocol.usdconfig import EventBlock, UsdConfig, dumps, loads, validate


@pytest.mark.dataset
@pytest.mark.parametrize("name", ["config.txt", "config_kalman.txt"])
def test_shared_configs_round_trip(name):
    text = dataset_file(name).read_text()
    config = loads(text)
    assert config.version == 1 and config.buffer_size == 2048 and config.file_stem == "log"
    assert config.enable_on_startup is False
    ff = config.block("fixedFrequency")
    assert (ff.frequency_hz, ff.mode) == (100, 1)
    assert ff.variables[:4] == ["lighthouse.delta", "stateEstimate.x", "stateEstimate.y",
                                "stateEstimate.z"]
    assert config.block("lhAngle").variables == []
    again = loads(dumps(config))
    assert _plain(again) == _plain(config)
    assert validate(config) == []


def _plain(config: UsdConfig):
    return (config.version, config.buffer_size, config.file_stem, config.enable_on_startup,
            [(b.event, b.variables, b.frequency_hz, b.mode) for b in config.blocks])


VARS = st.from_regex(r"[a-z]{1,8}\.[a-zA-Z]{1,8}", fullmatch=True)


@given(st.integers(1, 65536), st.booleans(),
       st.lists(st.tuples(st.sampled_from(["lhAngle", "estGyroscope", "lhCrossingBeam"]),
                          st.lists(VARS, max_size=5)), max_size=3, unique_by=lambda t: t[0]))
def test_written_configs_parse_back(size, enable, blocks):
    config = UsdConfig(buffer_size=size, enable_on_startup=enable,
                       blocks=[EventBlock("fixedFrequency", ["pm.vbat"], 50, 2)]
                       + [EventBlock(e, v) for e, v in blocks])
    assert _plain(loads(dumps(config))) == _plain(config)


def test_unknown_and_over_limit_entries_are_reported():
    lines = ["1", "1024", "log", "0", "on:fixedFrequency", "100", "3"]
    lines += [f"g.v{i}" for i in range(21)]
    lines += ["on:notAnEvent", "on:lhAngle", "badvariable"]
    problems = [str(p) for p in validate(loads("\n".join(lines)),
                                         known_variables={f"g.v{i}" for i in range(20)})]
    assert any("mode 3" in p for p in problems)
    assert any("21 variables, at most 20" in p for p in problems)
    assert any("unknown variable 'g.v20'" in p for p in problems)
    assert any("unknown event 'notAnEvent'" in p and p.startswith("line 29") for p in problems)
    assert any("'badvariable' is not group.name" in p for p in problems)


def test_comments_and_whitespace_are_stripped():
    config = loads("1 # v\n 512\t#b\nl og\n1\non:lhAngle\n  acc. x  # spaced\n")
    assert (config.buffer_size, config.file_stem, config.enable_on_startup) == (512, "log", True)
    assert config.block("lhAngle").variables == ["acc.x"]


@pytest.mark.parametrize("text, line", [("1\nbig\nlog\n0\n", 2), ("1\n2\n", 2),
                                        ("1\n2\nlog\n0\nlhAngle\n", 5),
                                        ("1\n2\nlog\n0\non:fixedFrequency\n100\n", 5)])
def test_unreadable_lines_are_named(text, line):
    with pytest.raises(ConfigFormatError) as e:
        loads(text)
    assert e.value.line == line
