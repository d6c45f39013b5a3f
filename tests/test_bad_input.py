"""Bad input to commands: exit status 2, one line on stderr naming what and where, no file
touched (issue 16's cases that gave tracebacks or were accepted without a word; issue 27's
outputs at a symlink, refused with --force too, before any work or connection); and hostile
datagrams to the mock: dropped alone, told once, and the mock answers on (issue 27)."""
from __future__ import annotations

import socket
from dataclasses import replace
from pathlib import Path

import pytest

from support import FIXTURES, SCENE_CONFIG, big_log, without_field
from lhlink.cli.main import main
from lhlink.mock.health import Health
from lhlink.mock.server import MockServer
from lhlink.protocol import system_config

LATIN1 = "geos:\n  0: {origin: [0, 0, 2.0]}  # caf\xe9\n".encode("latin-1")


@pytest.fixture
def files(tmp_path):
    (tmp_path / "latin1.yaml").write_bytes(LATIN1)
    config = system_config.load(SCENE_CONFIG)
    (tmp_path / "no-geos.yaml").write_text(system_config.dumps(replace(config, geometries={})))
    (tmp_path / "no-calibs.yaml").write_text(system_config.dumps(replace(config, calibrations={})))
    (tmp_path / "system-config.yaml").write_text(system_config.dumps(config))
    sample = (FIXTURES / "sample_log").read_bytes()
    for event, name in MISSING_FIELDS:
        (tmp_path / f"no-{event}.{name}").write_bytes(without_field(sample, event, name))
    links = tmp_path / "links"  # outputs' names taken by symlinks: to a file, or dangling
    links.mkdir()
    (tmp_path / "victim").write_text("mine")
    for name in ("to-victim", "fixedFrequency.csv", "log00.part", "replayed.npz"):
        (links / name).symlink_to(tmp_path / "victim")
    (links / "dangling").symlink_to(tmp_path / "escaped")
    return tmp_path


MISSING_FIELDS = [("lhAngle", "sensor"), ("lhAngle", "angle"), ("lhCrossingBeam", "x")]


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
    (["analyze", "{d}/nothing", "--report", "{d}/latin1.yaml"], "latin1.yaml exists; pass --force"),
    # former spellings of the estimators (lhlink.estimate.registry), refused naming the new ones
    (["analyze", "{d}", "--estimator", "replay-frames-relaxed"],
     "lhlink analyze: --estimator replay-frames-relaxed is now --estimator frames-relaxed"),
    (["replay", "{d}/log00", "--config", "{d}/no-geos.yaml", "--from-frames", "three-sensor"],
     "lhlink replay: --from-frames three-sensor is now --estimator frames-three-sensor"),
    (["replay", "{d}/log00", "--config", "{d}/no-geos.yaml", "--compensate-motion"],
     "lhlink replay: --compensate-motion is now --estimator frames-compensated"),
    (["decode", "{d}/log00", "--csv", "{d}/links"], "links/fixedFrequency.csv is a symlink"),
    (["decode", "{d}/log00", "--csv", "{d}/links", "--force"], "fixedFrequency.csv is a symlink"),
    (["decode", "{d}/log00", "--npz", "{d}/links/dangling", "--force"], "dangling is a symlink"),
    (["download", "udp://127.0.0.1:1", "-o", "{d}/log00"], "log00 exists; pass --force"),
    (["download", "udp://127.0.0.1:1", "-o", "{d}/links/log00", "--force"],
     "links/log00.part is a symlink; not writing through it"),
    (["download", "udp://127.0.0.1:1", "-o", "{d}/links/dangling"], "dangling is a symlink"),
    (["geometry", "download", "udp://127.0.0.1:1", "-o", "{d}/links/to-victim", "--force"],
     "to-victim is a symlink"),
    (["config", "write", "{d}/links/dangling"], "dangling is a symlink"),
    (["config", "write", "{d}/links/to-victim", "--force"], "to-victim is a symlink"),
    (["analyze", "{d}", "--json", "{d}/links/dangling", "--force"], "dangling is a symlink"),
    (["analyze", "{d}", "--report", "{d}/links/to-victim", "--force"], "to-victim is a symlink"),
    (["replay", "{d}/log00", "--config", "{d}/no-geos.yaml", "--out", "{d}/links/replayed.npz"],
     "replayed.npz is a symlink"),
    (["calibrate", "{d}", "--config", "{d}/no-geos.yaml", "-o", "{d}/links/dangling", "--force"],
     "dangling is a symlink"),
    (["tune", "{d}", "--json", "{d}/links/to-victim", "--force"], "to-victim is a symlink"),
]
# a log whose events lack a field the command reads: the file and the field, not a KeyError
CASES += [(["replay", f"{{d}}/no-{e}.{n}", "--config", "{d}/system-config.yaml"],
           f"{{d}}/no-{e}.{n}: its {e} events have no '{n}' field") for e, n in MISSING_FIELDS]
CASES.append((["mock", "--port", "0", "--replay", "{d}/no-lhAngle.sensor", "--config",
               "{d}/system-config.yaml", "--", "true"],
              "{d}/no-lhAngle.sensor: its lhAngle events have no 'sensor' field"))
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


# (datagram, what the mock's one line says, case): each stopped the mock, or could have
DATAGRAMS = [
    (bytes([0xD0]) + bytes(31), "CRTP payload of 31 bytes exceeds 30",
     "platform SET_CONT_WAVE of 31 bytes, echoed whole"),
    (bytes([0xFC]) + bytes(31), "CRTP payload of 31 bytes exceeds 30", "link-control echo of 31 bytes"),
    (bytes([0xF3, 0xFE, 0xFF]) + bytes(29), "CRTP payload of 31 bytes exceeds 30",
     "radio-chip RESET_INIT of 31 bytes"),
    (bytes([0x2C]) + bytes(63), "CRTP payload of 63 bytes exceeds 30", "parameter TOC of 63 bytes"),
]


@pytest.fixture
def mock(tmp_path):
    """A running mock and the lines it tells; stopped however the test ends."""
    lines = []
    with MockServer(port=0, card=tmp_path / "card", health=Health(lines.append)) as server:
        yield server, lines


@pytest.mark.parametrize("datagram, message", [c[:2] for c in DATAGRAMS], ids=[c[2] for c in DATAGRAMS])
def test_a_hostile_datagram_is_dropped_alone_and_told_once(mock, datagram, message):
    server, lines = mock
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(10)
        for _ in range(3):
            sock.sendto(datagram, (server.host, server.port))
        token = bytes([0xFC]) + b"still there?"
        sock.sendto(token, (server.host, server.port))
        assert sock.recv(64) == token  # nothing answered to the datagrams, the echo at once
    assert all(thread.is_alive() for thread in server._threads)
    assert sum(server.health.dropped_packets.values()) == 3
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("lhlink mock: "), lines
