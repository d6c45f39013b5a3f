"""``lhlink config check|write``: the card's config.txt before a recording."""
from __future__ import annotations

import json

import pytest

from support import dataset_file, run
from lhlink.protocol import usdconfig


@pytest.mark.dataset
@pytest.mark.parametrize("name, method", [("config.txt", "crossing-beam"),
                                          ("config_kalman.txt", "ekf")])
def test_the_dataset_configs_check_clean(capsys, name, method):
    code, out, _ = run(capsys, "config", "check", dataset_file(name), "--json")
    report = json.loads(out)
    assert code == 0 and report["problems"] == []
    caps = report["capabilities"]
    assert caps["alignment with motion capture"] and caps["crossing-beam replay from raw angles"]
    assert caps["EKF replay"] and caps["onboard crossing-beam accuracy and precision"] == (
        method == "crossing-beam")
    # lhAngle and friends are the 2021 firmware's: the current release skips them
    assert any("lhAngle" in n["message"] for n in report["notes"])


@pytest.mark.dataset
@pytest.mark.parametrize("name, method", [("config.txt", "crossing-beam")])
def test_written_set_up_is_the_datasets(tmp_path, capsys, name, method):
    path = tmp_path / "config.txt"
    assert run(capsys, "config", "write", path, "--method", method)[0] == 0
    ours, theirs = usdconfig.load(path), usdconfig.load(dataset_file(name))
    assert [(b.event, b.variables, b.frequency_hz, b.mode) for b in ours.blocks] == \
        [(b.event, b.variables, b.frequency_hz, b.mode) for b in theirs.blocks]
    assert (ours.buffer_size, ours.file_stem) == (theirs.buffer_size, theirs.file_stem)
    code, _, err = run(capsys, "config", "write", path)
    assert code == 2 and "exists" in err  # never overwritten unasked


def test_problems_are_named_by_line_and_exit_1(tmp_path, capsys):
    path = tmp_path / "config.txt"
    path.write_text("1\n1024\nlog\n0\non:fixedFrequency\n100\n1\nstateEstimate.x\n"
                    "stateEstimate.nope\non:notAnEvent\n")
    code, out, _ = run(capsys, "config", "check", path)
    assert code == 1
    assert f"{path}: line 9: unknown variable 'stateEstimate.nope'" in out
    assert "unknown event 'notAnEvent'" in out
    assert "NO  alignment with motion capture" in out


@pytest.mark.parametrize("content, words", [(b"1\nbig\nlog\n0\n", "line 2: buffer size 'big'"),
                                            (b"1\n2048\nl\xffg\n0\n", "line 3: not UTF-8")])
def test_an_unreadable_config_is_one_line(tmp_path, capsys, content, words):
    path = tmp_path / "config.txt"
    path.write_bytes(content)
    code, _, err = run(capsys, "config", "check", path)
    assert code == 2 and err.count("\n") == 1 and words in err and str(path) in err
