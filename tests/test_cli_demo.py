"""lhlink demo's output folder: what a rerun may reuse unasked, and what it must not touch."""
from __future__ import annotations

import pytest

from lhlink.cli.common import CliError
from lhlink.cli.demo import UNFINISHED, _prepare


def test_a_folder_an_earlier_demo_left_unfinished_is_reused_and_nothing_else(tmp_path):
    out = tmp_path / "lhlink-demo"
    _prepare(out, force=False)
    assert (out / UNFINISHED).is_file()  # marked until the demo ends well
    (out / "stationary").mkdir()
    (out / "stationary" / "log00").write_bytes(b"half")
    (out / "results.json").write_text("{}")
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
