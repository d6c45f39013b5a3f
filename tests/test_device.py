"""Device operations and the recording workflow, against the mock through real cflib."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from lhlink.mock.flight.setpoint import VELOCITY
from lhlink.mock.server import LinkSettings, MockServer
from lhlink.protocol import system_config, usdlog
from support import SCENE_CONFIG, big_log, dataset_scene, mock_server, run

# link timeouts for sessions run as processes: a loaded machine fetches the TOC slowly, and these
# tests are about what an interrupt or a lost link does, not about how fast a connection is
PATIENT = ("--timeout", "60", "--op-timeout", "30")


@pytest.fixture
def mock(tmp_path, monkeypatch):
    """A mock on the dataset's build: the sessions here record and analyse its Lighthouse events."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with mock_server(tmp_path, speed=4.0, scene=dataset_scene()) as server:
        yield server


def test_status_json(mock, capsys):
    code, out, _ = run(capsys, "status", mock.uri, "--json")
    status = json.loads(out)
    assert code == 0 and status["decks"] == {"lighthouse": True, "usd": True, "active_marker": True}
    assert status["usd"] == {"can_log": 1, "logging": 0}
    assert status["lighthouse"]["status"] == 2 and status["lighthouse"]["system_type"] == 2
    assert status["lighthouse"]["stations_geometry"] == [0, 1]
    assert status["battery_v"] == pytest.approx(4.1)


def test_geometry_upload_then_download_is_the_same_file(mock, capsys, tmp_path):
    mock.cf.lighthouse_memory.clear()  # a Crazyflie that knows nothing yet
    code, out, _ = run(capsys, "geometry", "upload", mock.uri, SCENE_CONFIG, "--persist", "--json")
    assert code == 0 and json.loads(out)["persisted"] is True
    assert mock.cf.persisted[-1] == (0b11, 0b11)
    saved = tmp_path / "down.yaml"
    assert run(capsys, "geometry", "download", mock.uri, "-o", saved)[0] == 0
    assert system_config.dumps(system_config.load(saved)) == system_config.dumps(
        system_config.load(SCENE_CONFIG))
    code, _, err = run(capsys, "geometry", "download", mock.uri, "-o", saved)
    assert code == 2 and "exists" in err  # never overwritten unasked


def test_an_lh1_config_in_an_lh2_room_is_uploaded_with_what_the_deck_then_receives(
        mock, capsys, tmp_path):
    code, out, err = run(capsys, "geometry", "upload", mock.uri, SCENE_CONFIG, "--json")
    assert code == 0 and json.loads(out)["received"] == [0, 1] and not err
    lh1 = tmp_path / "lh1.yaml"
    lh1.write_text(SCENE_CONFIG.read_text().replace("systemType: 2", "systemType: 1"))
    code, out, err = run(capsys, "geometry", "upload", mock.uri, lh1)
    assert code == 0 and "LH1" in out
    assert err.count("\n") == 1 and "receives no LH1 base station (lighthouse.bsReceive is 0)" in err


def test_invalid_geometry_file_is_refused_before_connecting(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SCENE_CONFIG.read_text().replace("systemType: 2", "systemType: 5"))
    code, _, err = run(capsys, "geometry", "upload", "udp://127.0.0.1:9", bad)
    assert code == 2 and err.count("\n") == 1 and "systemType" in err


def test_usd_start_stop_and_refusal(mock, capsys):
    assert run(capsys, "usd", "start", mock.uri)[0] == 0 and mock.cf.usd.logging
    mock.cf.set_param("activeMarker.mode", 1)  # as a session killed outright leaves them
    code, out, _ = run(capsys, "usd", "stop", mock.uri)
    assert code == 0 and not mock.cf.usd.logging and mock.cf.led_mode == 0
    assert "LEDs switched off" in out
    (mock.card / "config.txt").write_text("2\n")  # unreadable config: the deck cannot log
    mock.cf.usd.mount()  # the card taken out and put back
    code, _, err = run(capsys, "usd", "start", mock.uri)
    assert code == 2 and "usd.canLog is 0" in err


def test_missing_firmware_features_are_named(mock, capsys):
    items = mock.cf.params.items
    items[:] = [v for v in items if v.full_name != "usd.canLog"]
    code, _, err = run(capsys, "usd", "start", mock.uri)
    assert code == 2 and "lacks usd.canLog" in err


def test_no_answer_is_one_line(capsys):
    code, _, err = run(capsys, "status", "udp://127.0.0.1:9", "--timeout", "1")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "udp://127.0.0.1:9" in err


def test_a_connection_waits_while_the_crazyflie_answers_and_gives_up_on_silence(monkeypatch):
    """The connect limit is on silence: a table download a busy machine stretches to 100 s,
    with a packet every 0.9 s, succeeds under a 1 s limit; a Crazyflie that stops answering at
    50 s is given up 1 s later. A fake clock: the wait's own sleeps move it."""
    from lhlink.device import link
    clock = [0.0]
    monkeypatch.setattr(link.time, "monotonic", lambda: clock[0])

    class Download(threading.Event):
        def __init__(self, heard, silent_from):
            super().__init__()
            self.heard, self.silent_from = heard, silent_from

        def wait(self, timeout=None):
            clock[0] += timeout
            if clock[0] < self.silent_from:
                self.heard[0] = clock[0] - clock[0] % 0.9
            if clock[0] >= 100:
                self.set()
            return self.is_set()

    heard = [0.0]
    assert link._wait_while_heard(Download(heard, silent_from=1e9), heard, 1.0) and clock[0] >= 100
    clock[0], heard[0] = 0.0, 0.0
    assert not link._wait_while_heard(Download(heard, silent_from=50), heard, 1.0)
    assert 50 <= clock[0] <= 51


def test_download_with_lost_replies_is_verified(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    link = LinkSettings(read_loss=0.05, seed=3)
    with MockServer(port=0, card=tmp_path / "card", link=link) as mock:
        mock.cf.usd.last_closed = data = big_log(60_000)
        out = tmp_path / "log00"
        code, text, _ = run(capsys, "download", mock.uri, "-o", out)
    assert code == 0 and "CRC ok" in text
    assert out.read_bytes() == data and not (tmp_path / "log00.part").exists()


def test_disconnect_halfway_then_resume(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    data = big_log(48_000)
    chunks = -(-len(data) // 24)
    with MockServer(port=0, card=tmp_path / "card") as mock:
        mock.cf.usd.last_closed = data
        mock.link.disconnect_after_reads = 30 + chunks // 2  # the ~30 reads of connecting, then half
        out = tmp_path / "log00"
        code, _, err = run(capsys, "download", mock.uri, "-o", out, "--op-timeout", "2")
        assert code == 2 and "went silent" in err
        assert not out.exists()
        part = tmp_path / "log00.part"
        assert 0 < part.stat().st_size < len(data) and data.startswith(part.read_bytes())
        mock.link.disconnect_after_reads = None  # the link comes back
        code, text, _ = run(capsys, "download", mock.uri, "-o", out, "--resume")
    assert code == 0 and "resumed at byte" in text and out.read_bytes() == data


def test_session_folder_is_analysable(mock, capsys, tmp_path):
    out = tmp_path / "session"
    code, text, err = run(capsys, "session", mock.uri, "--out", out, "--duration", "4")
    assert code == 0, err
    assert not mock.cf.usd.logging and mock.cf.led_mode == 0
    log = usdlog.load(out / "log00")
    assert log.crc_ok and log["activeMarkerModeChanged"]["mode"].tolist() == [1, 0]
    meta = json.loads((out / "session.json").read_text())["sessions"][0]
    assert meta["files"]["log00"]["crc_ok"] and meta["method"] == "crossing-beam"
    assert (out / "mocap00.npy").exists() and (out / "system-config.yaml").exists()
    code, text, _ = run(capsys, "analyze", out)
    assert code == 0 and "stationary" in text
    # a second session in the same folder takes the next number
    assert run(capsys, "session", mock.uri, "--out", out, "--duration", "1")[0] == 0
    assert (out / "log01").exists() and (out / "mocap01.npy").exists()


def test_flight_session_is_accurate(mock, capsys, tmp_path):
    out = tmp_path / "flight"
    code, _, err = run(capsys, "session", mock.uri, "--out", out, "--fly", "random",
                       "--velocity", "0.5", "--duration", "12")
    assert code == 0, err
    from lhlink.analysis.folders import analyze_folder
    result = analyze_folder(out)
    assert not result.stationary and result.files[0].accuracy.mean_m < 0.01
    assert np.ptp(result.files[0].mocap.position[:, 2][~np.isnan(result.files[0].mocap.position[:, 2])]) > 0.5


def test_ctrl_c_mid_session_leaves_the_crazyflie_safe(mock, tmp_path):
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "lhlink.cli.main", "session", mock.uri, "--out",
                             str(tmp_path / "s"), "--duration", "600", *PATIENT],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    for line in proc.stderr:
        if "recording" in line:
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "interrupted" in out, err
    assert not mock.cf.usd.logging and mock.cf.led_mode == 0
    assert usdlog.load(tmp_path / "s" / "log00").crc_ok


def test_a_second_ctrl_c_stops_the_download_leaving_the_log_on_the_card(mock, tmp_path, capsys):
    """The link dies mid-download (the mock stops answering after a few reads): a download
    would wait out its stall timer; the second Ctrl-C ends it at once, with the Crazyflie
    already left safe, and says how to fetch the log, which then comes back whole."""
    mock.link.disconnect_after_reads = 8
    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "lhlink.cli.main", "session", mock.uri, "--out",
                             str(out), "--duration", "600", *PATIENT],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "recording" in line:
            proc.send_signal(signal.SIGINT)
        if "downloading log00" in line:
            proc.send_signal(signal.SIGINT)
            break
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, "".join(seen) + stderr
    assert f"lhlink download {mock.uri} -o {out / 'log00'} --resume" in stderr
    assert "went silent" not in stderr  # stopped by the user, not by the stall timer
    assert not mock.cf.usd.logging and mock.cf.led_mode == 0
    assert not (out / "log00").exists() and (mock.card / "log00").stat().st_size > 0
    assert json.loads((out / "session.json").read_text())["sessions"][0]["left_on_card"] == "log00"
    mock.link.disconnect_after_reads = None  # the link comes back: the advice works
    code, _, err = run(capsys, "download", mock.uri, "-o", out / "log00", "--resume")
    assert code == 0, err
    assert (out / "log00").read_bytes() == (mock.card / "log00").read_bytes()


def test_a_mock_killed_mid_session_is_reported_as_a_lost_link(tmp_path):
    server = MockServer(port=0, card=tmp_path / "card", speed=4.0).start()
    proc = subprocess.Popen([sys.executable, "-m", "lhlink.cli.main", "session", server.uri,
                             "--out", str(tmp_path / "s"), "--duration", "600", *PATIENT[:2]],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    for line in proc.stderr:
        if "recording" in line:
            server.stop()  # the Crazyflie is gone: its port closes
            break
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "connection lost" in lines[0], stderr
    assert f"lhlink usd stop {server.uri}" in lines[0] and "firmware lacks" not in lines[0]


def test_a_second_client_is_told_the_link_is_taken_and_the_first_keeps_it(mock, capsys):
    from lhlink.device.link import connect
    from lhlink.device.telemetry import Stream
    with connect(mock.uri) as device, Stream(device, ["stateEstimate.z"], period_ms=20) as tele:
        tele.next()
        code, _, err = run(capsys, "status", mock.uri)
        assert code == 2 and "another client is connected" in err and len(err.splitlines()) == 1
        before = tele.t_ms
        tele.next()  # the first client's log data still comes
        assert tele.t_ms > before
    assert run(capsys, "status", mock.uri)[0] == 0  # its socket closed: the link is free


def test_ekf_session_records_a_kalman_log(mock, capsys, tmp_path):
    out = tmp_path / "kalman"
    code, _, err = run(capsys, "session", mock.uri, "--out", out, "--method", "ekf", "--duration", "3")
    assert code == 0, err
    log = usdlog.load(out / "log00")
    assert "lhCrossingBeam" not in log and "lhAngle" in log
    ff = log["fixedFrequency"]
    est = np.stack([ff[f"stateEstimate.{a}"] for a in "xyz"], -1)[-50:]
    assert np.linalg.norm(est - mock.cf.pose(mock.cf.t), axis=1).max() < 0.01
    meta = json.loads((out / "session.json").read_text())["sessions"][0]
    assert meta["method"] == "ekf" and meta["parameters_set"]["lighthouse.method"] == 1


SQUARE_FLIGHT = '''
from cflib.positioning.motion_commander import MotionCommander


def fly(cf):
    """A 1 m square at 0.5 m, sides along the room's axes."""
    with MotionCommander(cf, default_height=0.5) as mc:
        mc.forward(1.0, velocity=0.4)
        mc.left(1.0, velocity=0.4)
        mc.back(1.0, velocity=0.4)
        mc.right(1.0, velocity=0.4)
'''


def _commanded_velocities(commander) -> list:
    """Every setpoint the commander takes, as (simulated s, vx, vy) of its horizontal velocity
    (0 for a setpoint of another kind), recorded as the mock takes them."""
    taken, take = [], commander.set

    def set(setpoint, priority, t_s):
        take(setpoint, priority, t_s)
        if commander.setpoint is setpoint:
            moving = setpoint.mode["x"] == setpoint.mode["y"] == VELOCITY
            taken.append((t_s, *(setpoint.velocity[:2] if moving else (0.0, 0.0))))
    commander.set = set
    return taken


def _displacement(commanded: list) -> np.ndarray:
    """Where the commanded velocities take a body, each held until the next setpoint."""
    t, vx, vy = np.array(commanded, float).T
    dt = np.diff(t, append=t[-1])
    return np.cumsum(np.stack([vx * dt, vy * dt], axis=1), axis=0)


def test_a_motion_commander_square_is_recorded_and_accurate(tmp_path, capsys, monkeypatch):
    """The user's own cflib flight in a session: MotionCommander flies in real time, so the mock does too."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    script = tmp_path / "square.py"
    script.write_text(SQUARE_FLIGHT)
    errors, path = [], []  # |stateEstimate - truth| and the truth while flying, seen by the mock

    def watch(mock, stop):
        while not stop.wait(0.05):
            with mock.lock:
                cf = mock.cf
                truth = cf.pose(cf.t)
                if truth[2] > 0.3:
                    est = [cf.logvars.by_name(f"stateEstimate.{a}").get() for a in "xyz"]
                    errors.append(float(np.linalg.norm(np.subtract(est, truth))))
                    path.append(truth)

    with MockServer(dataset_scene(), port=0, card=tmp_path / "card") as mock:
        commanded = _commanded_velocities(mock.cf.stabilizer.commander)
        stop = threading.Event()
        watcher = threading.Thread(target=watch, args=(mock, stop), daemon=True)
        watcher.start()
        code, _, err = run(capsys, "session", mock.uri, "--out", tmp_path / "square", "--fly", script)
        stop.set()
        watcher.join()
        assert code == 0, err
        assert not mock.cf.usd.logging and mock.cf.led_mode == 0 and mock.cf.pose(mock.cf.t)[2] < 0.05
    # the packaged deck works as the dataset's (its frames, its 2021 pulse processor, which gives
    # the EKF a station's sweeps when its second one comes): errors of the real deck's kind, whose
    # EKF flight's mean error is 1.4 cm, its 95th percentile 2.5 cm (dataset README,
    # lh2_kalman_flight)
    # (a pose where the firmware's rule rejects every group a while leaves the EKF on its IMU:
    # the largest errors, 9-16 cm, in such spells of 0.2 s, sampled here on the wall clock; their
    # share moves the 95th percentile between 3.6 and 5.2 cm from run to run)
    assert len(errors) > 100 and np.median(errors) < 0.02 and np.percentile(errors, 95) < 0.06
    from lhlink.analysis.folders import analyze_folder
    result = analyze_folder(tmp_path / "square")
    flying = np.array(path)
    # MotionCommander times each side by the wall clock (a sleep between velocity setpoints), so
    # how far it asks the Crazyflie to go depends on how busy the machine is: the body flies the
    # square the setpoints make on the mock's own clock, a side of about 1 m on a quiet machine
    asked = _displacement(commanded)
    for axis in (0, 1):
        assert 0.5 < np.ptp(asked[:, axis]) < 1.5, np.ptp(asked, axis=0)
        assert np.ptp(flying[:, axis]) == pytest.approx(np.ptp(asked[:, axis]), abs=0.1)
    assert np.median(flying[:, 2]) == pytest.approx(0.5, abs=0.05)
    assert not result.stationary and result.files[0].accuracy.mean_m < 0.01  # as the HL flights


FAILING_FLIGHT = '''
import time


def fly(cf):
    cf.high_level_commander.takeoff(0.5, 1.0)
    time.sleep(1.5)
    raise RuntimeError("boom")
'''


def test_a_flight_script_that_fails_mid_air_is_landed_before_the_link_closes(tmp_path, capsys):
    """The session lands the Crazyflie and waits until the supervisor no longer counts a flight
    (cflib's zero set point at close would stop the motors in the air, or lock it), then says
    in one line what failed."""
    script = tmp_path / "failing.py"
    script.write_text(FAILING_FLIGHT)
    with MockServer(port=0, card=tmp_path / "card") as mock:
        code, _, err = run(capsys, "session", mock.uri, "--out", tmp_path / "s", "--fly", script)
        with mock.lock:
            cf = mock.cf
            assert code == 2
            assert err.strip().splitlines()[-1] == (f"lhlink session: {mock.uri}: the flight script "
                                                     "failed: RuntimeError: boom")
            assert cf.pose(cf.t)[2] < 0.05 and not cf.stabilizer.supervisor.is_flying
            assert not cf.usd.logging and cf.led_mode == 0


def test_a_flight_script_without_fly_is_refused_before_connecting(tmp_path, capsys):
    script = tmp_path / "nothing.py"
    script.write_text("x = 1\n")
    code, _, err = run(capsys, "session", "udp://127.0.0.1:9", "--out", tmp_path / "s", "--fly", script)
    assert code == 2 and err.strip() == f"lhlink session: {script}: defines no fly(cf) function"
