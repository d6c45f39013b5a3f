"""Bad input to commands: exit status 2, one line on stderr naming what and where, no file
touched (issue 16's cases that gave tracebacks or were accepted without a word; issue 27's
outputs at a symlink, refused with --force too, before any work or connection, and its inputs
that hung, ate memory or gave tracebacks); and hostile datagrams to the mock: dropped alone,
told once, and the mock answers on (issue 27)."""
from __future__ import annotations

import io
import json
import socket
from dataclasses import replace
from pathlib import Path

import pytest
from numpy.lib import format as npy_format

from support import FIXTURES, SCENE_CONFIG, big_log, mock_server, run, without_field
from lhlink.cli.main import main
from lhlink.device import download as device_download
from lhlink.mock.health import Health
from lhlink.mock.server import MockServer
from lhlink.protocol import safe_yaml, system_config, usdlog
from lhlink.protocol.usdlog import (FIXED_FREQUENCY_ID, EventType, Field, LogWriter,
                                    encode_header, loads)
from lhlink.protocol.usdlog.schema import MAX_FIELDS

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


def wide_log(n_fields: int, records: int = 3) -> bytes:
    """One event of ``n_fields`` byte fields (a header's most is 65535)."""
    et = EventType(1, "wide", tuple(Field(f"v{i}", "B") for i in range(n_fields)))
    writer = LogWriter(2, (et,))
    for k in range(records):
        writer.add("wide", 1000 * k, [k % 256] * n_fields)
    return writer.finish()


def varied_log(n_types: int, rounds: int = 4) -> bytes:
    """``n_types`` event types of one float each, every one recorded ``rounds`` times."""
    types = tuple(EventType(i, f"e{i}", (Field("x", "f"),)) for i in range(n_types))
    writer = LogWriter(2, types)
    for k in range(rounds):
        for et in types:
            writer.add(et.name, 1000 * (k * n_types + et.id), [float(et.id)])
    return writer.finish()


def too_many_fields() -> bytes:
    """A header declaring more fields in all than one event may hold (no records needed)."""
    half = tuple(Field(f"v{i}", "B") for i in range(MAX_FIELDS // 2 + 1))
    return encode_header(2, (EventType(1, "a", half), EventType(2, "b", half)))


def lh1_sweeps() -> bytes:
    """A 2026.08 log whose sweeps came from LH1 stations (plane tilt 0), with its IMU samples."""
    imu = tuple(Field(f"{g}.{a}", "f") for g in ("gyro", "acc") for a in "xyz")
    sweep = EventType(1, "estSweepAngle", tuple(Field(n, t) for n, t in (
        ("sensorId", "B"), ("baseStationId", "B"), ("sweepId", "B"), ("t", "f"),
        ("sweepAngle", "f"))))
    writer = LogWriter(2, (EventType(FIXED_FREQUENCY_ID, "fixedFrequency", imu), sweep))
    for k in range(20):
        writer.add("fixedFrequency", 10_000 * k, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        writer.add("estSweepAngle", 10_000 * k + 5, [0, 0, 0, 0.0, 0.1])
    return writer.finish()


# "billion laughs": 9 levels of 9 aliases, 387 million strings for whoever walks the data
ALIAS_BOMB = ('a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"{c}: &{c} [*{b},*{b},*{b},*{b},*{b},*{b},*{b},*{b},*{b}]\n"
    for b, c in zip("abcdefgh", "bcdefghi"))).encode()
LONG = "x" * 1_000_000  # a line of a megabyte: an error quotes the start of it
SCENE_VALUES = {"imu": "imu: 5", "motion": "motion: [1, 2]", "seed": "seed: .inf",
                "rate": "mocap: {rate_hz: 0}", "negative-rate": "mocap: {rate_hz: -5}",
                "drift": "clock_drift_ppm: .nan", "battery": "battery_v: .nan",
                "max-n-bs": "max_n_bs: 17", "one-station": "max_n_bs: 1",
                "stations-text": "max_n_bs: four",
                "firmware": "firmware: 2024.10"}


def scene(line: str) -> bytes:
    return f"system_config: {SCENE_CONFIG}\n{line}\n".encode()


MADE = {  # files a case names, made only for the cases that name them
    "bomb.yaml": lambda: ALIAS_BOMB,
    "big.yaml": lambda: b"# " + b"x" * safe_yaml.MAX_BYTES + b"\n",
    "long.txt": lambda: f"cf1 {LONG}\n".encode(),
    "long-config.txt": lambda: f"1\n1024\nlog\n0\n{LONG}\n".encode(),
    "damaged/session.json": lambda: b'{"sessions": [{"uri": "udp://',
    **{f"scene-{k}.yaml": lambda line=line: scene(line) for k, line in SCENE_VALUES.items()},
    "fields.log": too_many_fields,
    "lh1-sweeps.log": lh1_sweeps,
}


CASES = [
    (["mock", "--scene", "{d}/latin1.yaml"], "latin1.yaml: line 2: not UTF-8"),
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
    (["analyze", "{d}", "--jobs", "0"], "lhlink analyze: --jobs 0: a number of processes, 1 or more"),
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
    # issue 27's inputs: each hung, ate memory, gave a traceback or quoted a whole line
    (["decode", "{d}/fields.log"], f"fields.log: more than {MAX_FIELDS} fields declared"),
    (["geometry", "upload", "udp://127.0.0.1:1", "{d}/bomb.yaml"],
     "bomb.yaml: line 5: more than 50000 values with aliases expanded"),
    (["replay", "{d}/log00", "--config", "{d}/bomb.yaml"], "bomb.yaml: line 5: more than"),
    (["mock", "--scene", "{d}/bomb.yaml"], "bomb.yaml: line 5: more than 50000 values"),
    (["geometry", "upload", "udp://127.0.0.1:1", "{d}/big.yaml"], "big.yaml: larger than 256 KiB"),
    (["mock", "--scene", "{d}/big.yaml"], "big.yaml: larger than 256 KiB"),
    (["mock", "--scene", "{d}/scene-imu.yaml"], "scene-imu.yaml: imu 5: a mapping"),
    (["mock", "--scene", "{d}/scene-motion.yaml"], "scene-motion.yaml: motion [1, 2]: a mapping"),
    (["mock", "--scene", "{d}/scene-seed.yaml"], "scene-seed.yaml: seed inf: a whole number"),
    (["mock", "--scene", "{d}/scene-rate.yaml"], "scene-rate.yaml: mocap.rate_hz 0: frames"),
    (["mock", "--scene", "{d}/scene-negative-rate.yaml"], "mocap.rate_hz -5: frames per second"),
    (["mock", "--scene", "{d}/scene-drift.yaml"], "scene-drift.yaml: clock_drift_ppm nan:"),
    (["mock", "--scene", "{d}/scene-battery.yaml"], "scene-battery.yaml: battery_v nan: volts"),
    (["mock", "--scene", "{d}/scene-max-n-bs.yaml"], "scene-max-n-bs.yaml: max_n_bs 17: the "
     "firmware's CONFIG_DECK_LIGHTHOUSE_MAX_N_BS, a whole number 2 to 16"),
    (["mock", "--scene", "{d}/scene-one-station.yaml"], "scene-one-station.yaml: max_n_bs 1: the"),
    (["mock", "--scene", "{d}/scene-stations-text.yaml"], "max_n_bs 'four': the firmware's"),
    (["mock", "--scene", "no-such-room"],
     "lhlink mock: no-such-room: no such scene file, nor a packaged scene (one of default, "),
    (["mock", "--scene", "{d}/scene-firmware.yaml"],
     "scene-firmware.yaml: firmware 2024.1: one of 2026.08, 2021"),
    (["session", "--swarm", "{d}/long.txt", "--out", "{d}/out"],
     f"long.txt:1: '{LONG[:60]}...' is not a URI"),
    (["config", "check", "{d}/long-config.txt"],
     f"long-config.txt: line 5: expected 'on:<event>', got '{LONG[:60]}...'"),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/damaged"],
     "damaged/session.json: not a list of sessions (JSONDecodeError: "),
    (["session", "udp://127.0.0.1:1", "--out", "{d}/damaged"], "; move it aside to record here"),
    (["replay", "{d}/lh1-sweeps.log", "--config", "{d}/system-config.yaml", "--estimator", "ekf"],
     "the config is for LH2 but the log's sweeps are LH1's"),
]
# geometry estimate and the hand (issue 26): refused before any connection or file
CASES += [
    (["mock", "--port", "0", "--control", "70000"], "--control 70000: a TCP port is 0-65535"),
    (["geometry", "estimate", "-o", "{d}/out.yaml"], "a URI to measure with, or --samples"),
    (["geometry", "estimate", "-o", "{d}/out.yaml", "--samples", "{d}/latin1.yaml"],
     "--samples without a URI needs --calibs"),
    (["geometry", "estimate", "-o", "{d}/out.yaml", "--samples", "{d}/system-config.yaml",
      "--calibs", "{d}/system-config.yaml"], "system-config.yaml: not a cfclient geometry session"),
    (["geometry", "estimate", "-o", "{d}/out.yaml", "--samples", "{d}/big.yaml",
      "--calibs", "{d}/system-config.yaml"], "big.yaml: larger than 256 KiB"),
    (["geometry", "estimate", "udp://127.0.0.1:1", "-o", "{d}/out.yaml", "--hand", "here"],
     "--hand here: [HOST:]PORT"),
    (["geometry", "estimate", "udp://127.0.0.1:1", "-o", "{d}/out.yaml", "--space", "-1"],
     "--space -1: 0 or more"),
    (["geometry", "estimate", "udp://127.0.0.1:1", "-o", "{d}/links/to-victim", "--force"],
     "to-victim"),
    (["geometry", "estimate", "udp://127.0.0.1:1", "-o", "{d}/system-config.yaml"],
     "system-config.yaml exists; pass --force"),
    (["geometry", "estimate", "udp://127.0.0.1:1", "-o", "{d}/out.yaml", "--hand", "1"],
     "hand at 127.0.0.1:1: cannot connect"),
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
    for name, make in MADE.items():
        if any(f"{{d}}/{name.split('/')[0]}" in a for a in argv):
            (files / name).parent.mkdir(exist_ok=True)
            (files / name).write_bytes(make())
    before = {p: p.read_bytes() for p in files.rglob("*") if p.is_file()}
    code = main([a.format(d=files) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err[:1000]
    assert message.format(d=files) in err and len(err.strip().splitlines()) == 1, err[:1000]
    assert len(err) < 500, err[:1000]  # an excerpt of the input at most, never all of it
    assert {p: p.read_bytes() for p in files.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("log, event, fields, count", [
    (lambda: wide_log(65535), "wide", 65535, 3),  # once ~9 min: fields checked pairwise
    (lambda: varied_log(5000), "e4999", 1, 4),  # once over 60 s: a pass per type
], ids=["65535 fields", "5000 event types"])
def test_a_log_as_wide_or_varied_as_a_header_allows_decodes_in_one_pass(tmp_path, capsys, log,
                                                                       event, fields, count):
    (tmp_path / "log00").write_bytes(log())
    assert main(["decode", str(tmp_path / "log00"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["crc_ok"] and len(summary["events"][event]["fields"]) == fields
    assert summary["events"][event]["count"] == count


def test_a_log_damaged_every_few_records_decodes_in_one_pass():
    """Each damaged stretch once cost a walk over the rest of the file."""
    writer = LogWriter(2, (EventType(1, "a", (Field("x", "f"),)),))
    for k in range(20_000):
        writer.add("a", 1000 * k, [1.0])
    data = bytearray(writer.finish())
    first = len(data) - 4 - 20_000 * 14
    for k in range(20, 20_000, 20):
        data[first + 14 * k] = 0x77  # an id no event has
    log = loads(bytes(data))
    assert len(log.skipped) == 999 and len(log["a"]) == 20_000 - 999


def ekf_log() -> bytes:
    """A log of the onboard EKF's positions alone: analysable, though with no LED sync."""
    et = EventType(FIXED_FREQUENCY_ID, "fixedFrequency",
                   tuple(Field(f"stateEstimate.{a}", "f") for a in "xyz"))
    writer = LogWriter(2, (et,))
    for k in range(100):
        writer.add("fixedFrequency", 10_000 * k, [0.0, 0.0, 1.0])
    return writer.finish()


def huge_npy_header() -> bytes:
    """A ``.npy`` header claiming a 2.9 TiB array, with 64 bytes after it."""
    header = io.BytesIO()
    npy_format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                               "shape": (100_000_000_000, 4)})
    return header.getvalue() + bytes(64)


@pytest.mark.parametrize("name, data, message", [
    ("swarm.txt", b"cf1 radio://0/20\ncf2 nonsense\n",
     "swarm.txt:2: 'nonsense' is not a URI (radio://..., udp://...); no separations for"),
    ("cf1/mocap00.npy", huge_npy_header(),
     "mocap00.npy: its header's shape (100000000000, 4) takes 3200000000000 bytes, the file "
     "holds 64"),
], ids=["swarm.txt", "mocap header"])
def test_analyze_names_a_bad_file_beside_the_logs_and_goes_on(tmp_path, capsys, name, data,
                                                            message):
    (tmp_path / "cf1").mkdir()
    (tmp_path / "cf1" / "log00").write_bytes(ekf_log())
    (tmp_path / name).write_bytes(data)
    code = main(["analyze", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 1 and "Table II" in out and "cf1" in out
    assert [line for line in err.splitlines() if message in line], err
    assert "Traceback" not in err


@pytest.fixture
def linked_mock(tmp_path, monkeypatch):
    """A mock commands reach through cflib (its table of contents cached in the test's folder)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with mock_server(tmp_path, speed=4.0) as server:
        yield server


@pytest.mark.parametrize("record", [b'{"uri": "udp://127.0.0.1:', b"[1, 2]", b"\xff\xfe"],
                         ids=["cut short", "not a mapping", "not UTF-8"])
def test_a_damaged_part_record_makes_resume_start_over(linked_mock, capsys, tmp_path, record):
    mock = linked_mock
    mock.cf.usd.last_closed = data = big_log(2_000)
    out = tmp_path / "log00"
    (tmp_path / "log00.part").write_bytes(b"\0" * 500)  # whose bytes no one can now tell
    (tmp_path / "log00.part.json").write_bytes(record)
    code, text, err = run(capsys, "download", mock.uri, "-o", out, "--resume")
    assert code == 0 and out.read_bytes() == data and "CRC ok" in text
    assert "log00.part.json is damaged" in err and "starting over" in err


def test_a_session_list_damaged_while_recording_keeps_the_recording(linked_mock, capsys,
                                                                     tmp_path, monkeypatch):
    """Damaged before the session it is refused (in the table above); damaged while the
    Crazyflie records, the log is downloaded and kept, and the line says so."""
    out = tmp_path / "session"
    download_log = device_download.download_log

    def damaging(device, path, **kwargs):
        (out / "session.json").write_text('{"sessions": ')
        return download_log(device, path, **kwargs)
    monkeypatch.setattr(device_download, "download_log", damaging)
    code, _, err = run(capsys, "session", linked_mock.uri, "--out", out, "--duration", "1")
    error = [line for line in err.splitlines() if line.startswith("lhlink session:")]
    assert code == 2 and len(error) == 1, err
    assert "session.json: not a list of sessions" in error[0]
    assert error[0].endswith("; the recording is kept (log00, mocap00.npy) but not listed there")
    assert usdlog.load(out / "log00").crc_ok and (out / "mocap00.npy").exists()
    assert (out / "session.json").read_text() == '{"sessions": '  # left as it was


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
