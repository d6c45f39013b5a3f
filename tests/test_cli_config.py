"""``lhlink config check|write``: the card's config.txt before a recording, for each firmware build."""
from __future__ import annotations

import json

import pytest

from support import dataset_file, run
from lhlink.analysis.recording_setup import paper_setup
from lhlink.estimate import replay_v2
from lhlink.mock.server import CARD_CONFIGS
from lhlink.protocol import usdconfig
from lhlink.protocol.firmware import BUILDS, DATASET_BUILD, FIRMWARE_RELEASE

ALIGN, CB, EKF = ("alignment with motion capture", "onboard crossing-beam accuracy and precision",
                  "onboard EKF accuracy and precision")
CB_REPLAY, EKF_REPLAY, FRAMES = ("crossing-beam replay from the logged angles", "EKF replay",
                                 "raw FPGA frames")
HEADER = "1\n2048\nlog\n0\non:fixedFrequency\n100\n1\nstateEstimate.x\nstateEstimate.y\n" \
         "stateEstimate.z\non:activeMarkerModeChanged\n"


def _source(tmp_path, source: str):
    """A config file: the dataset's (``dataset:NAME``), one ``config write`` makes
    (``written:BUILD:METHOD``), a fresh mock card's (``card:BUILD``), or ``text:...``."""
    kind, _, rest = source.partition(":")
    if kind == "dataset":
        return dataset_file(rest)  # skips without the dataset
    if kind == "card":
        return CARD_CONFIGS[rest]
    path = tmp_path / "config.txt"
    if kind == "written":
        build, method = rest.split(":")
        usdconfig.dump(paper_setup(method, build), path)
    else:
        path.write_text(HEADER + rest)
    return path


CASES = [
    # (config, build, exit status, the analyses a recording with it supports)
    pytest.param("dataset:config.txt", DATASET_BUILD, 0, {ALIGN, CB, EKF, CB_REPLAY, EKF_REPLAY,
                                                           FRAMES}, marks=pytest.mark.dataset),
    # the case: 2026.08 skips lhAngle, lhCrossingBeam and lhUartFrame
    pytest.param("dataset:config.txt", FIRMWARE_RELEASE, 1, {ALIGN, EKF},
                 marks=pytest.mark.dataset),
    pytest.param("dataset:config_kalman.txt", DATASET_BUILD, 0, {ALIGN, EKF, CB_REPLAY,
                                                                  EKF_REPLAY, FRAMES},
                 marks=pytest.mark.dataset),
    pytest.param("dataset:config_kalman.txt", FIRMWARE_RELEASE, 1, {ALIGN, EKF},
                 marks=pytest.mark.dataset),
    # 2026.08's crossing beam is replayed from the angles its estPosition events carry
    ("written:2026.08:crossing-beam", FIRMWARE_RELEASE, 0, {ALIGN, CB, EKF, CB_REPLAY}),
    ("written:2026.08:ekf", FIRMWARE_RELEASE, 0, {ALIGN, EKF, EKF_REPLAY}),
    ("written:2021:crossing-beam", DATASET_BUILD, 0, {ALIGN, CB, EKF, CB_REPLAY, EKF_REPLAY,
                                                      FRAMES}),
    ("written:2021:ekf", FIRMWARE_RELEASE, 1, {ALIGN, EKF}),
    # 2026.08's set-up on the 2021 build: nothing skipped, but its crossing beam is lhCrossingBeam
    ("written:2026.08:crossing-beam", DATASET_BUILD, 0, {ALIGN, EKF}),
    ("card:2026.08", FIRMWARE_RELEASE, 0, {ALIGN, CB, EKF, CB_REPLAY, EKF_REPLAY}),
    ("card:2021", DATASET_BUILD, 0, {ALIGN, CB, EKF, CB_REPLAY, EKF_REPLAY}),
    ("card:2021", FIRMWARE_RELEASE, 1, {ALIGN, EKF}),
    # estPosition without delta: the crossing beam's estimates cannot be judged (delta < 0.1 m)
    ("text:on:estPosition\nlighthouse.x\nlighthouse.y\nlighthouse.z\n", FIRMWARE_RELEASE, 0,
     {ALIGN, EKF}),
    # a variable the firmware lacks is skipped: exit 1, and the estimates lack it
    ("text:on:estPosition\nlighthouse.x\nlighthouse.y\nlighthouse.zz\nlighthouse.delta\n",
     FIRMWARE_RELEASE, 1, {ALIGN, EKF}),
    ("text:on:lhUartFrame\n", FIRMWARE_RELEASE, 1, {ALIGN, EKF}),
    ("text:on:lhUartFrame\n", DATASET_BUILD, 0, {ALIGN, EKF, FRAMES}),
]


@pytest.mark.parametrize("source, build, status, supported", CASES)
def test_what_a_config_supports_on_each_build(tmp_path, capsys, source, build, status, supported):
    path = _source(tmp_path, source)
    code, out, _ = run(capsys, "config", "check", path, "--firmware", build, "--json")
    report = json.loads(out)
    assert report["firmware"] == build
    assert code == status and bool(report["problems"]) == (status == 1)
    assert {name for name, yes in report["capabilities"].items() if yes} == supported


@pytest.mark.dataset
def test_2026_08_tells_what_replaces_the_datasets_events(capsys):
    code, out, _ = run(capsys, "config", "check", dataset_file("config.txt"))  # 2026.08: default
    assert code == 1 and "3 problems for firmware 2026.08" in out and "no problems" not in out
    assert "line 19: unknown event 'lhAngle' (skipped by the firmware)" in out
    assert "lhAngle is the 2021 build's sweep angles; 2026.08 logs them as estSweepAngle" in out
    assert "lhUartFrame is the 2021 build's raw FPGA frames; 2026.08 does not log them" in out
    assert "NO  raw FPGA frames" in out and "NO  crossing-beam replay from the logged angles" in out


def test_a_trigger_of_one_method_says_so(tmp_path, capsys):
    code, out, _ = run(capsys, "config", "check", _source(tmp_path, "card:2026.08"))
    assert code == 0 and "estSweepAngle is fired only with lighthouse.method 1 (ekf)" in out
    assert "estPosition is fired only with lighthouse.method 0 (crossing-beam)" in out


@pytest.mark.dataset
@pytest.mark.parametrize("name, method", [("config.txt", "crossing-beam")])
def test_written_2021_set_up_is_the_datasets(tmp_path, capsys, name, method):
    path = tmp_path / "config.txt"
    assert run(capsys, "config", "write", path, "--method", method, "--firmware", "2021")[0] == 0
    ours, theirs = usdconfig.load(path), usdconfig.load(dataset_file(name))
    assert [(b.event, b.variables, b.frequency_hz, b.mode) for b in ours.blocks] == \
        [(b.event, b.variables, b.frequency_hz, b.mode) for b in theirs.blocks]
    assert (ours.buffer_size, ours.file_stem) == (theirs.buffer_size, theirs.file_stem)
    code, _, err = run(capsys, "config", "write", path)
    assert code == 2 and "exists" in err  # never overwritten unasked


@pytest.mark.parametrize("build", BUILDS)
def test_written_set_ups_check_clean_on_their_build(tmp_path, capsys, build):
    for method in ("crossing-beam", "ekf"):
        path = tmp_path / f"{method}.txt"
        assert run(capsys, "config", "write", path, "--firmware", build, "--method", method)[0] == 0
        assert run(capsys, "config", "check", path, "--firmware", build)[0] == 0
    written = usdconfig.load(tmp_path / "crossing-beam.txt")
    if build == FIRMWARE_RELEASE:  # the crossing beam's estimates, and the angles they came from
        assert written.block("estPosition").variables == [
            "lighthouse.x", "lighthouse.y", "lighthouse.z", "lighthouse.delta",
            *replay_v2.CROSSING_BEAM_ANGLES]
        ekf = usdconfig.load(tmp_path / "ekf.txt")  # the sweeps and yaw errors the filter took
        assert [b.event for b in ekf.blocks][-2:] == ["estSweepAngle", "estYawError"]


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
