"""lhlink demo: its first lines in plain words, the page it writes and names, and its output
folder: what a rerun may reuse unasked, and what it must not touch."""
from __future__ import annotations

import shutil

import pytest

from support import record
from lhlink.cli import demo
from lhlink.cli.common import CliError
from lhlink.cli.demo import UNFINISHED, _prepare
from lhlink.mock.scene import load, standing


def test_the_first_lines_say_what_is_simulated_and_what_is_measured_in_plain_words():
    lines = demo.what_it_shows(load(demo.DEMO_SCENE))
    text = " ".join(lines)
    assert lines[0].startswith("lhlink demo:") and "no hardware" in lines[0]
    assert any(line.strip().startswith("simulated:") for line in lines)
    assert any(line.strip().startswith("measured") for line in lines)
    for words in ("2 Lighthouse V2 base stations", "motion-capture system", "300 frames a second",
                  "15 ms late", "misses the sweeps", "SD card pauses", "standing still", "flight"):
        assert words in text, words
    for jargon in ("Noise.measured", "FPGA", "pulse processor", " rad", "firmware'", "e-05"):
        assert jargon not in text, jargon


def test_the_analysis_writes_the_page_and_names_it(swept_folder, tmp_path, capsys):
    """The demo's last step on two recordings (a flight and 2 s standing): the tables, and the
    one page of them and the figures, its path printed."""
    out = tmp_path / "lhlink-demo"
    shutil.copytree(swept_folder[1], out / "flight")
    scene = load(demo.DEMO_SCENE)
    record(out / "stationary", standing(scene.system, [0.2, -0.1, 0.0]), 2.0)
    assert demo.analyse(out) == 0
    printed = capsys.readouterr().out
    page = out / "report.html"
    assert page.read_text().lstrip().lower().startswith("<!doctype html")
    assert f"on one page: {page} (open it in a browser)" in printed
    assert "Table III" in printed and "flight/log00" in printed
    assert (out / "results.json").is_file() and any((out / "plots").iterdir())


def test_a_folder_an_earlier_demo_left_unfinished_is_reused_and_nothing_else(tmp_path):
    out = tmp_path / "lhlink-demo"
    _prepare(out, force=False)
    assert (out / UNFINISHED).is_file()  # marked until the demo ends well
    (out / "stationary").mkdir()
    (out / "stationary" / "log00").write_bytes(b"half")
    (out / "results.json").write_text("{}")
    (out / "report.html").write_text("<html>")
    (out / "notes.txt").write_text("the user's")
    _prepare(out, force=False)  # the failed demo's folder: reused
    assert sorted(p.name for p in out.iterdir()) == sorted([UNFINISHED, "notes.txt"])
    (out / UNFINISHED).unlink()  # a demo that ended well: its results are kept
    with pytest.raises(CliError, match="not empty"):
        _prepare(out, force=False)
    _prepare(out, force=True)
    assert (out / "notes.txt").read_text() == "the user's"


def test_a_symlink_as_the_demo_folder_is_refused(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(CliError, match="not a folder"):
        _prepare(tmp_path / "out", force=True)
    assert not any((tmp_path / "elsewhere").iterdir())
