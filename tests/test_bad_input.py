"""Bad input to commands: exit status 2, one line on stderr naming what and where, no file
touched (issue 16's cases that gave tracebacks or were accepted without a word)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from lhlink.cli.main import main
from lhlink.protocol import system_config
from test_device import SCENE_CONFIG, big_log

LATIN1 = "geos:\n  0: {origin: [0, 0, 2.0]}  # caf\xe9\n".encode("latin-1")


@pytest.fixture
def files(tmp_path):
    (tmp_path / "latin1.yaml").write_bytes(LATIN1)
    config = system_config.load(SCENE_CONFIG)
    (tmp_path / "no-geos.yaml").write_text(system_config.dumps(replace(config, geometries={})))
    (tmp_path / "no-calibs.yaml").write_text(system_config.dumps(replace(config, calibrations={})))
    return tmp_path


CASES = [
    (["mock", "--scene", "{d}/latin1.yaml"], "latin1.yaml: not UTF-8"),
    (["mock", "--port", "70000"], "--port 70000"),
    (["mock", "--loss", "1.5"], "--loss 1.5"),
    (["mock", "--rate", "-1"], "--rate -1"),
    (["mock", "--latency-ms", "-5"], "--latency-ms -5"),
    (["geometry", "upload", "udp://127.0.0.1:1", "{d}/latin1.yaml"], "latin1.yaml"),
    (["replay", "{d}/log00", "--config", "{d}/latin1.yaml"], "latin1.yaml"),
    (["geometry", "upload", "udp://127.0.0.1:1", "{d}/no-geos.yaml"], "no base-station geometry"),
    (["geometry", "upload", "udp://127.0.0.1:1", "{d}/no-calibs.yaml"], "no base-station calibration"),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/out", "--fly", "sweep", "--velocity", "0"],
     "--velocity 0"),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/out", "--duration", "-5"], "--duration -5"),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/out", "--duration", "nan"], "--duration nan"),
    (["status", "udp://127.0.0.1:1", "--timeout", "nan"], "--timeout nan"),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/log00/out"], "--out {d}/log00/out: cannot write"),
    (["analyze", "{d}/nothing"], "nothing: not a folder"),
    (["analyze", "{d}/latin1.yaml"], "latin1.yaml: not a folder"),
    # former spellings of the estimators (lhlink.estimate.registry), refused naming the new ones
    (["analyze", "{d}", "--estimator", "replay-frames-relaxed"],
     "lhlink analyze: --estimator replay-frames-relaxed is now --estimator frames-relaxed"),
    (["replay", "{d}/log00", "--config", "{d}/no-geos.yaml", "--from-frames", "three-sensor"],
     "lhlink replay: --from-frames three-sensor is now --estimator frames-three-sensor"),
    (["replay", "{d}/log00", "--config", "{d}/no-geos.yaml", "--compensate-motion"],
     "lhlink replay: --compensate-motion is now --estimator frames-compensated"),
]
if Path("/proc/self").is_dir():  # a folder that exists and takes no files, even for root
    CASES.append((["session", "udp://127.0.0.1:1", "--out", "/proc"], "--out /proc: cannot write"))


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_a_bad_input_exits_2_with_one_line_and_touches_nothing(files, capsys, argv, message):
    (files / "log00").write_bytes(big_log(10))
    before = {p: p.read_bytes() for p in files.rglob("*") if p.is_file()}
    code = main([a.format(d=files) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert message.format(d=files) in err and len(err.strip().splitlines()) == 1, err
    assert {p: p.read_bytes() for p in files.rglob("*") if p.is_file()} == before
