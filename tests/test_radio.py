"""cflib's own radio and serial drivers through a virtual Crazyradio and a virtual serial port.

The round trip is shortened (the tests check what the radio does, not how
fast), and each test has an air folder of its own (the fixture).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import LighthouseMemHelper
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger

from lhlink.cli.main import main
from lhlink.radio.air import AIR_ENV, AirConditions, RadioAddress
from lhlink.radio.install import environment
from lhlink.mock.server import MockServer
from lhlink.protocol import system_config, usdlog
from support import SCENE_CONFIG, big_log, mock_server

cflib.crtp.init_drivers()
FAST = AirConditions(rtt_ms=0.5)
HERE = RadioAddress.parse("80/2M/E7E7E7E7E7")


@pytest.fixture
def cache(tmp_path_factory):
    """One TOC cache for the module: only the first connection fetches the whole TOC."""
    return str(tmp_path_factory.getbasetemp() / "radio-toc-cache")


def mock_at(tmp_path, radio=HERE, conditions=FAST, name="card", **kwargs):
    return mock_server(tmp_path, name, radio=radio, conditions=conditions, **kwargs)


def scan(address=None) -> list:
    """cflib's scan, each link once (every init_drivers() call in a process adds its drivers
    again, so a test run that calls it twice finds everything twice)."""
    return sorted({tuple(found) for found in cflib.crtp.scan_interfaces(address)})


def test_scan_finds_the_virtual_dongle_and_the_mocks(virtual_crazyradio, tmp_path, cache):
    with mock_at(tmp_path), mock_at(tmp_path, RadioAddress.parse("20/250K/E7E7E7E701"), name="b"):
        assert scan() == [("radio://0/80/2M", "")]  # the default address
        assert scan(0xE7E7E7E701) == [("radio://0/20/250K/E7E7E7E701", "")]
        by_serial = "radio://1CEC0DE000/80/2M/E7E7E7E7E7"  # the dongle chosen by its serial number
        with SyncCrazyflie(by_serial, cf=Crazyflie(rw_cache=cache)) as scf:
            assert scf.cf.link.get_name() == "radio" and scf.cf.param.get_value("deck.bcLighthouse4") == "1"


@pytest.mark.parametrize("safelink", [True, False])
def test_connect_parameters_logging_and_lighthouse_memory(virtual_crazyradio, tmp_path, cache, safelink):
    with mock_at(tmp_path, safelink=safelink) as mock:
        with SyncCrazyflie(HERE.uri(), cf=Crazyflie(rw_cache=cache)) as scf:
            assert scf.cf.link._thread._has_safelink is safelink
            assert float(scf.cf.param.get_value("pid_rate.pitch_kp")) == 250.0  # pid.h
            scf.cf.param.set_value("pid_attitude.roll_kp", 7.0)
            config = LogConfig("state", period_in_ms=10)
            config.add_variable("stabilizer.roll", "float")
            config.add_variable("lighthouse.status", "uint8_t")
            with SyncLogger(scf, config) as logger:
                samples = [entry for _, entry in zip(range(50), logger)]
            geometries = {}
            done = threading.Event()
            LighthouseMemHelper(scf.cf).read_all_geos(lambda geos: (geometries.update(geos), done.set()))
            assert done.wait(20)
        assert mock.cf.params.by_name("pid_attitude.roll_kp").get() == 7.0
    gaps = [b[0] - a[0] for a, b in zip(samples, samples[1:])]
    assert len(samples) == 50 and all(gap > 0 and gap % 10 == 0 for gap in gaps)
    if safelink:  # without it an ACK that comes too late for the dongle loses its payload, as in the air
        assert set(gaps) == {10}
    assert {v["lighthouse.status"] for _, v, _ in samples} == {2}
    truth = mock.cf.lighthouse_memory.geometries
    assert sorted(k for k, g in geometries.items() if g.valid) == [k for k, g in enumerate(truth) if g.valid]
    assert all(geometries[k].origin == pytest.approx(list(truth[k].origin)) for k in geometries if geometries[k].valid)


@pytest.mark.parametrize("safelink, loss", [(True, 0.2), (False, 0.0)])
def test_a_download_is_verified_with_safelink_and_without(
        virtual_crazyradio, tmp_path, capsys, monkeypatch, safelink, loss):
    """Loss with safelink, as every nRF firmware since 2015 (esb.c). Without it every lost ACK
    loses its answer (the chip cannot tell a retry from a new packet) and cflib resends only
    requests that expect a reply: at 5 % loss its connect hangs on a lost protocol-version
    answer, so that case is measured without loss."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    data = big_log(2_000)
    lossy = AirConditions(rtt_ms=0.5, loss_up=loss, loss_down=loss)
    for conditions in (FAST, lossy) if loss else (FAST,):  # the first fills lhlink's TOC cache
        with mock_at(tmp_path, conditions=conditions, safelink=safelink) as mock:
            mock.cf.usd.last_closed = data
            out = tmp_path / "log00"
            out.unlink(missing_ok=True)
            code = main(["download", HERE.uri(), "-o", str(out), "--timeout", "60"])
            text, err = capsys.readouterr()
        assert code == 0, err
        assert "CRC ok" in text and out.read_bytes() == data


def test_a_dongle_on_another_channel_or_address_finds_nothing(virtual_crazyradio, tmp_path):
    with mock_at(tmp_path, RadioAddress.parse("20/2M/E7E7E7E701")) as mock:
        for uri in ("radio://0/21/2M/E7E7E7E701", "radio://0/20/2M/E7E7E7E702"):
            failed = threading.Event()
            cf = Crazyflie()
            cf.connection_failed.add_callback(lambda uri, message: failed.set())
            cf.open_link(uri)
            assert failed.wait(30), uri
            cf.close_link()
        assert mock.chip.heard == 0


def test_two_mocks_on_one_channel_both_answer_through_one_dongle(virtual_crazyradio, tmp_path, cache):
    first, second = RadioAddress.parse("60/2M/E7E7E7E701"), RadioAddress.parse("60/2M/E7E7E7E702")
    with mock_at(tmp_path, first, name="a") as a, mock_at(tmp_path, second, name="b") as b:
        a.cf.set_param("pid_attitude.roll_kp", 1.0)
        b.cf.set_param("pid_attitude.roll_kp", 2.0)
        with SyncCrazyflie(first.uri(), cf=Crazyflie(rw_cache=cache)) as one, \
                SyncCrazyflie(second.uri(), cf=Crazyflie(rw_cache=cache)) as two:
            values = (one.cf.param.get_value("pid_attitude.roll_kp"),
                      two.cf.param.get_value("pid_attitude.roll_kp"))
    assert values == ("1.0", "2.0")


SERIAL_CLIENT = """
import sys
import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger
cflib.crtp.init_drivers(enable_serial_driver=True)
with SyncCrazyflie("serial://lhlink-cf0", cf=Crazyflie(rw_cache=sys.argv[1])) as scf:
    print("parameters", sum(len(group) for group in scf.cf.param.toc.toc.values()))
    config = LogConfig("state", 10)
    config.add_variable("stabilizer.roll", "float")
    with SyncLogger(scf, config) as logger:
        print("samples", len([entry for _, entry in zip(range(20), logger)]))
    # cflib 0.1.34: a ping sent after close_link's last packet waits forever for a clear-to-send
    # from a closed port (a race in cflib, on a real Crazyflie too); stopped before closing
    scf.cf.link_statistics.stop()
"""


def test_a_serial_connection_through_the_virtual_port_reads_the_toc_and_logs(tmp_path, monkeypatch):
    """A companion computer's ``serial://`` script, unmodified, in a process with the hook; run
    twice, as a user runs a script again (the second finds the TOC in its cache)."""
    monkeypatch.setenv(AIR_ENV, str(tmp_path / "air"))
    with MockServer(port=0, card=tmp_path / "card", serial="lhlink-cf0"):
        env = dict(os.environ, **environment(1))
        for _ in range(2):
            result = subprocess.run([sys.executable, "-c", SERIAL_CLIENT, str(tmp_path / "cache")],
                                    env=env, capture_output=True, text=True, timeout=120)
            assert result.returncode == 0, result.stderr[-2000:]
            assert "parameters 335" in result.stdout  # firmware-toc.csv
            assert "samples 20" in result.stdout


def test_lhlink_commands_over_the_radio(virtual_crazyradio, tmp_path, capsys, monkeypatch):
    """status, geometry, usd, session and its download: the same commands as on udp://."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    uri = HERE.uri()

    def lhlink(*argv):  # the mock shares this interpreter with cflib: allow for a slow connect
        code = main([str(a) for a in argv] + ["--timeout", "60"])
        out, err = capsys.readouterr()
        assert code == 0, err
        return out

    with mock_at(tmp_path) as mock:
        status = json.loads(lhlink("status", uri, "--json"))
        assert status["lighthouse"]["status"] == 2 and status["usd"] == {"can_log": 1, "logging": 0}
        mock.cf.lighthouse_memory.clear()
        lhlink("geometry", "upload", uri, SCENE_CONFIG)
        lhlink("geometry", "download", uri, "-o", tmp_path / "down.yaml")
        assert system_config.dumps(system_config.load(tmp_path / "down.yaml")) == \
            system_config.dumps(system_config.load(SCENE_CONFIG))
        lhlink("usd", "start", uri)
        assert mock.cf.usd.logging
        lhlink("usd", "stop", uri)
        lhlink("session", uri, "--out", tmp_path / "session", "--duration", "2")
        assert not mock.cf.usd.logging and mock.cf.led_mode == 0
    log = usdlog.load(tmp_path / "session" / "log00")
    assert log.crc_ok and log["activeMarkerModeChanged"]["mode"].tolist() == [1, 0]
    assert (tmp_path / "session" / "mocap00.npy").stat().st_size > 0
