"""The mock Crazyflie through cflib's public API only, and its simulation against known truth."""
from __future__ import annotations

import socket
import struct
import threading

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import LighthouseBsCalibration, LighthouseBsGeometry, LighthouseMemHelper
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger

from support import (ManualClock, connected, dataset_scene, read_memory,
                     refresh_memories, set_param, smallest_log)
from lhlink.estimate.registry import IDEAL, LH2_FIRMWARE
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.flight.stabilizer import RATE_HZ
from lhlink.mock.health import Health
from lhlink.mock.scene import DEFAULT_SCENE, SCENES, load
from lhlink.mock.server import BASE_PORT, IDLE_WAKE_S, MockServer, catch_up
from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import usdlog
from lhlink.protocol.crtp import Mem, Packet, Port


def test_scan_finds_the_mock(tmp_path):
    for port in range(BASE_PORT, BASE_PORT + 10):
        try:
            mock = MockServer(port=port, card=tmp_path).start()
            break
        except OSError:
            continue
    else:
        pytest.skip("no free port in 19850-19859")
    try:
        assert [mock.uri, ""] in cflib.crtp.scan_interfaces()
    finally:
        mock.stop()


def test_connects_and_reconnects_from_the_toc_cache(tmp_path):
    with MockServer(port=0, card=tmp_path / "card") as mock:
        for _ in range(2):
            with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "cache"))) as scf:
                scf.wait_for_params()
                assert scf.cf.param.get_value("deck.bcLighthouse4") == "1"
        assert len(list((tmp_path / "cache").glob("*.json"))) == 2  # log and param TOCs cached


def test_parameters_round_trip_for_every_type(tmp_path):
    with connected(tmp_path) as (mock, scf):
        cf = scf.cf
        model = mock.cf.params
        seen = set()
        for var in model.items:
            assert float(cf.param.get_value(var.full_name)) == pytest.approx(var.get()), var.full_name
            seen.add(var.ctype)
        writes = {"activeMarker.front": 42, "kalman.initialX": 1.25, "lighthouse.method": 1}
        for name, value in writes.items():
            assert float(set_param(cf, name, value)) == value
            assert mock.cf.params.by_name(name).get() == value
        assert seen >= {"uint8_t", "uint16_t", "uint32_t", "float"}


def test_sync_logger_streams_state_at_100_hz(tmp_path):
    with connected(tmp_path, speed=5.0) as (mock, scf):
        config = LogConfig("state", period_in_ms=10)
        for axis in "xyz":
            config.add_variable(f"stateEstimate.{axis}", "float")
        stamps = []
        with SyncLogger(scf, config) as logger:
            for timestamp, values, _ in logger:
                stamps.append(timestamp)
                assert np.isfinite(values["stateEstimate.x"])
                if timestamp - stamps[0] >= 10_000:  # 10 s of Crazyflie time
                    break
        expected = (stamps[-1] - stamps[0]) // 10 + 1
        assert len(stamps) >= 0.99 * expected and expected >= 1000


def test_lighthouse_memory_helper_round_trip_and_persist(tmp_path):
    with connected(tmp_path) as (mock, scf):
        helper = LighthouseMemHelper(scf.cf)
        geos, cals = {}, {}
        for sid in (0, 1):
            g = LighthouseBsGeometry()
            g.origin = [1.0 + sid, -2.0, 2.5]
            g.rotation_matrix = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
            g.valid = True
            c = LighthouseBsCalibration()
            c.sweeps[0].phase, c.sweeps[1].tilt, c.uid, c.valid = 0.01 * sid, -0.05, 77 + sid, True
            geos[sid], cals[sid] = g, c
        done = threading.Event()
        result = {}
        helper.write_geos(geos, lambda ok: (result.setdefault("geo", ok), done.set()))
        assert done.wait(10) and result["geo"]
        done.clear()
        helper.write_calibs(cals, lambda ok: (result.setdefault("cal", ok), done.set()))
        assert done.wait(10) and result["cal"]
        done.clear()
        helper.read_all_geos(lambda got: (result.setdefault("geos", got), done.set()))
        assert done.wait(10)
        done.clear()
        helper.read_all_calibs(lambda got: (result.setdefault("cals", got), done.set()))
        assert done.wait(10)
        for sid in (0, 1):
            assert result["geos"][sid].origin == pytest.approx(geos[sid].origin)
            assert result["geos"][sid].valid
            assert result["cals"][sid].uid == 77 + sid
            assert result["cals"][sid].sweeps[0].phase == pytest.approx(0.01 * sid)
        answered = threading.Event()
        scf.cf.loc.receivedLocationPacket.add_callback(
            lambda pk: answered.set() if pk.type == scf.cf.loc.LH_PERSIST_DATA else None)
        scf.cf.loc.send_lh_persist_data_packet([0, 1], [0, 1])
        assert answered.wait(5)
        assert mock.cf.persisted[-1] == (0b11, 0b11)


def test_usd_log_read_over_memory_holds_the_configured_events(tmp_path):
    with connected(tmp_path, speed=4.0, scene=dataset_scene()) as (mock, scf):
        cf = scf.cf
        assert cf.param.get_value("usd.canLog") == "1"
        set_param(cf, "lighthouse.method", 0)  # the crossing beam (the firmware's default is the EKF)
        set_param(cf, "activeMarker.mode", 0)
        assert set_param(cf, "usd.logging", 1) == "1"
        set_param(cf, "activeMarker.mode", 1)
        config = LogConfig("wait", period_in_ms=10)
        config.add_variable("stateEstimate.x", "float")
        with SyncLogger(scf, config) as logger:  # let 2 s of Crazyflie time pass
            first = next(iter(logger))[0]
            for timestamp, _, _ in logger:
                if timestamp - first > 2000:
                    break
        set_param(cf, "activeMarker.mode", 0)
        assert set_param(cf, "usd.logging", 0) == "0"
        refresh_memories(cf)
        (mem,) = cf.mem.get_mems(Mem.TYPE_USD)
        data = read_memory(cf, mem)
    log = usdlog.loads(data)
    assert log.crc_ok and not log.truncated
    for event in ("lhAngle", "lhCrossingBeam", "fixedFrequency", "activeMarkerModeChanged"):
        assert event in log, event
    assert log["activeMarkerModeChanged"]["mode"].tolist() == [1, 0]
    assert log["fixedFrequency"].type.fields[0].name == "lighthouse.delta"
    assert (tmp_path / "card" / "log00").read_bytes() == data


def _recv(s) -> Packet:
    """The next packet that is not console text (the boot messages come first)."""
    while True:
        pk = Packet.from_bytes(s.recv(64))
        if pk.port != Port.CONSOLE:
            return pk


def test_bad_packets_get_error_replies_and_the_mock_goes_on(tmp_path):
    with MockServer(port=0, card=tmp_path) as mock:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(5)
        s.connect((mock.host, mock.port))
        lh_id, lh = mock.cf.memories.of_type(Mem.TYPE_LIGHTHOUSE)
        s.send(Packet(Port.MEM, Mem.READ, struct.pack("<BIB", lh_id, lh.size - 4, 20)).to_bytes())
        reply = _recv(s)
        assert reply.data[5] != 0  # read past the end: an error status, no data
        s.send(Packet(Port.MEM, Mem.READ, struct.pack("<BIB", 99, 0, 4)).to_bytes())
        assert _recv(s).data[5] != 0  # no such memory
        for junk in (b"\x4d", b"\x2d\x01", b"\xe3\x00\x01", bytes([0x52, 0xFF, 0xFF])):
            s.send(junk)  # short and unknown requests are ignored
        s.send(Packet(Port.LINKCTRL, 0, b"still there?").to_bytes())
        assert _recv(s).data == b"still there?"
        s.close()


def _run(cf: SimCrazyflie, seconds: float) -> None:
    cf.advance(cf.t + seconds)


def test_crossing_beam_matches_truth_without_noise(tmp_path):
    scene = dataset_scene()  # the 2021 deck's estimates, as on_estimate gives them
    scene.noise.angle_std_rad = 0.0
    scene.noise.occlusion_prob = 0.0
    scene.pulse_processor = IDEAL  # ideal sweeps: every estimate from one instant's angles
    cf = SimCrazyflie(scene, tmp_path)
    cf.set_param("lighthouse.method", 0)
    truth, estimates = [], []
    cf.lighthouse.on_estimate = lambda p, d: (estimates.append(p), truth.append(cf.pose(cf.t)))
    _run(cf, 0.5)
    cf.stabilizer.planner.takeoff(cf.t, 1.0, 0.0, False, 2.0)  # the high-level commander's
    _run(cf, 2.5)
    cf.stabilizer.planner.go_to(cf.t, False, False, [0.6, 0.4, 1.2], 0.0, 3.0)
    _run(cf, 4.0)
    # flown there by the PID controller (its position integrator overshoots a few cm, as onboard)
    assert np.abs(cf.pose(cf.t) - [0.6, 0.4, 1.2]).max() < 0.1
    err = np.linalg.norm(np.array(estimates) - np.array(truth), axis=1)
    assert len(err) > 200 and np.median(err) < 1e-3


def test_same_seed_same_log(tmp_path):
    logs = []
    for k in range(2):
        cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path / str(k))
        (tmp_path / str(k)).mkdir()
        import shutil
        shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path / str(k))
        cf.usd.mount()
        cf.usd.set_logging(1, cf.cf_us(0))
        _run(cf, 2.0)
        cf.usd.set_logging(0, cf.cf_us(cf.t))
        logs.append(cf.usd.last_closed)
    assert logs[0] == logs[1] and len(logs[0]) > 10_000


def _simulated_session(folder, latency_ms: float):
    """A hand-held sweep with the LEDs on from start to end, logged and seen by the mocap."""
    from lhlink.analysis.core.alignment import AlignmentInput, align, search_offsets
    from lhlink.estimate.series import onboard
    from lhlink.analysis.core.alignment import sync_events
    from lhlink.mock.motion import Sweep
    from support import last_log, record
    scene = dataset_scene()  # its crossing beam logged as lhCrossingBeam
    scene.pulse_processor = IDEAL  # ideal sweeps: a known truth to align with, nothing lost
    scene.mocap.latency_ms = latency_ms
    scene.clock_drift_ppm, scene.mocap.clock_drift_ppm = 2000.0, -500.0  # drift worth finding
    scene.motion = Sweep([0.0, 0.0, 1.0], [0.7, 0.6, 0.4], start_s=0.0)
    cf = record(folder, scene, 15.0)
    log = last_log(cf)
    mocap = cf.mocap_recordings["log00"]
    problem = AlignmentInput(onboard(log), mocap, *sync_events(log))
    offsets, _ = search_offsets(problem)
    return scene, log, mocap, offsets, align(problem, offsets)


def test_analysis_recovers_the_scene(tmp_path):
    from scipy.spatial.transform import Rotation
    from lhlink.analysis.core.alignment import sync_events
    scene, log, mocap, offsets, result = _simulated_session(tmp_path / "a", 15.0)
    angle = Rotation.from_matrix(result.rotation @ scene.mocap.rotation.T).magnitude()
    # the crossing beam's delay in motion (its two stations' sweeps a beat of their rotor rates
    # apart) tilts the fit: 0.16 degrees here with the stations' true rates (0.07 with the rates
    # the ideal level had before), a few millimetres across the metre-wide sweep
    assert np.degrees(angle) < 0.25
    assert np.abs(result.translation - scene.mocap.translation_m).max() < 2e-3
    assert result.mean_error_m < 5e-3  # what is left is the crossing beam's own delay in motion
    # the rescaling took out the two clocks' drift (2.5e-3), to within what the two offsets can
    # tell apart (the crossing beam lags the motion by up to a rotor period, 20 ms in 15 s)
    drift = 1 + scene.clock_drift_ppm * 1e-6
    start, end = sync_events(log)
    ratio = ((mocap.t_ms[-1] - mocap.t_ms[0]) / (end - start + offsets[1] - offsets[0])
             / ((1 + scene.mocap.clock_drift_ppm * 1e-6) / drift))
    assert ratio == pytest.approx(1.0, abs=1e-3)
    # the offsets also hold the crossing beam's own delay (its two stations' frames are up to
    # a rotation apart), so the latency shows as the difference of two otherwise equal runs
    *_, later, _ = _simulated_session(tmp_path / "b", 45.0)
    assert later[0] - offsets[0] == pytest.approx(-30.0 * drift, abs=1.0)
    assert later[1] - offsets[1] == pytest.approx(-30.0 * drift, abs=1.0)


@pytest.mark.dataset
def test_replaying_a_shared_log_reproduces_its_estimates(tmp_path):
    import shutil
    from lhlink.mock.playback import attach_replay
    path = smallest_log("lh2_crossingBeam_jitter")
    if path is None:
        pytest.skip("no lh2_crossingBeam_jitter in this dataset")
    shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path)
    cf = SimCrazyflie(dataset_scene(), tmp_path)  # the recording's build
    cf.set_param("lighthouse.method", 0)
    deck = attach_replay(cf, path, path.parent / "system-config.yaml")
    cf.usd.set_logging(1, cf.cf_us(0))
    while not deck.finished:
        _run(cf, 1.0)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    mine, ref = usdlog.loads(cf.usd.last_closed)["lhCrossingBeam"], usdlog.load(path)["lhCrossingBeam"]
    assert len(mine) == len(ref)
    for axis in "xyz":
        assert np.abs(mine[axis] - ref[axis]).max() < 1e-5


def test_usd_memory_follows_the_firmware_rules(tmp_path):
    import shutil
    shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path)
    cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path)
    _, usd = cf.memories.of_type(Mem.TYPE_USD)
    assert usd.size == 0 and usd.read(0, 4) is None  # nothing closed since boot
    cf.usd.set_logging(1, cf.cf_us(0))
    _run(cf, 1.0)
    assert usd.size == 0 and usd.read(0, 1) is None  # not while logging
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    assert usd.size == (tmp_path / "log00").stat().st_size
    assert usd.read(usd.size - 4, 4) == (tmp_path / "log00").read_bytes()[-4:]
    assert usd.read(usd.size - 3, 4) is None  # past the end
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    assert cf.usd.name == "log01"  # the first free name


def test_the_mock_never_replaces_a_file_on_its_card(tmp_path):
    import shutil
    shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path)
    foreign = tmp_path / "mocap00.npy"
    foreign.write_bytes(b"the user's own file")
    cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path)
    for logging in (False, True):  # LEDs on and off, without and then with a log recorded
        if logging:
            cf.usd.set_logging(1, cf.cf_us(cf.t))
        cf.set_param("activeMarker.mode", 1)
        _run(cf, 0.5)
        cf.set_param("activeMarker.mode", 0)
        if logging:
            cf.usd.set_logging(0, cf.cf_us(cf.t))
    assert foreign.read_bytes() == b"the user's own file"
    console = b"".join(pk.data for pk in cf.outbox if pk.port == Port.CONSOLE).decode()
    assert "no log was recorded while the LEDs were lit" in console
    assert "mocap00.npy exists on the card; not replaced" in console
    cf.usd.set_logging(1, cf.cf_us(cf.t))  # the next log pairs with a new mocap file
    cf.set_param("activeMarker.mode", 1)
    _run(cf, 0.5)
    cf.set_param("activeMarker.mode", 0)
    cf.set_param("activeMarker.mode", 1)  # a second lit stretch in the same log replaces only its own file
    _run(cf, 0.2)
    cf.set_param("activeMarker.mode", 0)
    assert len(mocap_format.load(tmp_path / "mocap01.npy").t_ms) < 0.3 * 300


def test_ring_buffer_drops_events_when_the_card_is_slow(tmp_path):
    import shutil
    shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path)
    cf = SimCrazyflie(dataset_scene(), tmp_path)  # a 2021 card: the deck's angles fill it
    cf.usd.write_rate = 5_000  # bytes/s: far below what the events need
    cf.usd.set_logging(1, cf.cf_us(0))
    _run(cf, 2.0)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    log = usdlog.loads(cf.usd.last_closed)
    assert cf.usd.dropped > 100 and log.crc_ok and log.record_count > 100


def test_uploaded_geometry_takes_effect(tmp_path):
    from lhlink.protocol.lighthouse_mem import geometry_address
    scene = dataset_scene()  # the 2021 deck's estimates, as on_estimate gives them
    scene.noise.angle_std_rad = 0.0
    cf = SimCrazyflie(scene, tmp_path)
    cf.set_param("lighthouse.method", 0)
    est = []
    cf.lighthouse.on_estimate = lambda p, d: est.append(p)
    _run(cf, 1.0)
    before = np.median(est, axis=0)
    moved = scene.system.geometries[0]
    shifted = type(moved)(moved.origin + [0.0, 0.0, 0.3], moved.rotation, True)
    cf.lighthouse_memory.write(geometry_address(0), shifted.to_bytes())
    est.clear()
    _run(cf, 1.0)
    after = np.median(est, axis=0)
    assert np.abs(before - cf.pose(0)).max() < 1e-3
    assert np.linalg.norm(after - before) > 0.05  # the Crazyflie believes the station moved


def test_two_mocks_at_once_each_list_their_memories(tmp_path):
    with MockServer(port=0, card=tmp_path / "a") as a, MockServer(port=0, card=tmp_path / "b") as b:
        assert a.port != b.port
        for mock in (a, b):
            with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "cache"))) as scf:
                assert scf.cf.param.get_value("usd.canLog") == "1"
                types = [m.type for m in scf.cf.mem.mems]
                assert types.count(Mem.TYPE_ONE_WIRE) == 3  # one per attached deck
                assert {Mem.TYPE_LIGHTHOUSE, Mem.TYPE_USD, Mem.TYPE_SIM_MOCAP, Mem.TYPE_TRAJECTORY,
                        Mem.TYPE_MEMORY_TESTER, Mem.TYPE_DECK, Mem.TYPE_EEPROM} <= set(types)


def test_mock_command_serves_until_interrupted(tmp_path):
    import signal
    import subprocess
    import sys
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "lhlink.cli.main", "mock", "--port", str(port),
                             "--card", str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert f"udp://127.0.0.1:{port}" in line
        with SyncCrazyflie(f"udp://127.0.0.1:{port}", cf=Crazyflie(rw_cache=str(tmp_path))) as scf:
            assert scf.cf.param.get_value("deck.bcUSD") == "1"
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 130


def test_the_packaged_scene_simulates_the_frames_and_says_so(tmp_path):
    """lhlink demo's and lhlink mock's scene: the packaged room with the dataset deck's frames,
    its 2021 pulse processor, the noise measured for LH2 and the card's stalls, each the default
    of a scene that names none; ``pulse_processor: ideal`` gives ideal sweeps. The line the demo
    and ``lhlink mock`` print names them. The scene runs firmware 2026.08 unless told otherwise;
    the demo runs it on the dataset's build, whose card logs the deck's frames."""
    from dataclasses import replace
    from lhlink.cli.demo import DEMO_FIRMWARE, DEMO_SCENE
    from lhlink.mock.decks.lighthouse import MEASURED_ANGLE_STD_RAD
    demo = load(DEMO_SCENE)
    assert DEMO_SCENE == DEFAULT_SCENE and demo.firmware == "2026.08" and DEMO_FIRMWARE == "2021"
    assert demo.pulse_processor is LH2_FIRMWARE and demo.card_stalls
    assert demo.noise.angle_std_rad == MEASURED_ANGLE_STD_RAD[2] and demo.noise.occlusion_prob == 0
    assert "'firmware' pulse processor" in demo.deck_model()
    assert "measured LH2 sweep noise, 2.3e-05 rad" in demo.deck_model()
    ideal = tmp_path / "ideal.yaml"
    ideal.write_text(f"like: {DEFAULT_SCENE}\nsystem_config: {SCENES / 'default-system-config.yaml'}\n"
                     "pulse_processor: ideal\n")
    assert load(ideal).pulse_processor is IDEAL and "ideal sweeps" in load(ideal).deck_model()
    # the frames are what the deck logs: a few simulated seconds give lhUartFrame events
    (tmp_path / "config.txt").write_text("1\n4096\nlog\n0\non:lhUartFrame\non:lhCrossingBeam\n")
    cf = SimCrazyflie(replace(demo, firmware=DEMO_FIRMWARE), tmp_path)  # as the demo runs it
    cf.set_param("lighthouse.method", 0)
    cf.set_param("usd.logging", 1)
    cf.advance(3.0)
    cf.set_param("usd.logging", 0)
    log = usdlog.load(tmp_path / cf.usd.last_name)
    assert len(log["lhUartFrame"]) > 1000 and 0 < len(log["lhCrossingBeam"]) < 3 * 50


def test_an_estimator_that_fails_at_every_step_leaves_the_mock_answering_cflib(tmp_path, monkeypatch):
    """Issue 27: an EKF that fails at every step (there, a geometry uploaded through cflib
    turned its state to NaN and the table sine raised ValueError) stopped the mock. The mock
    skips the estimator's steps, says so once, and goes on answering and logging."""
    from lhlink.estimate.ekf import Ekf

    def diverged(*args, **kwargs):
        raise ValueError("cannot convert float NaN to integer")

    lines = []
    with connected(tmp_path, speed=2.0, health=Health(lines.append)) as (mock, scf):
        cf = scf.cf
        set_param(cf, "lighthouse.method", 1)  # the EKF
        monkeypatch.setattr(Ekf, "predict", diverged)
        config = LogConfig("after", period_in_ms=10)
        config.add_variable("stateEstimate.x", "float")
        with SyncLogger(scf, config) as logger:
            samples, first = [], None
            for timestamp, values, _ in logger:  # a simulated second of log data, failing
                first = timestamp if first is None else first
                samples.append(values["stateEstimate.x"])
                if timestamp - first >= 1000:
                    break
        assert len(samples) >= 90 and np.isfinite(samples).all()  # the last estimate it had
        assert cf.param.get_value("deck.bcLighthouse4") == "1"  # still answering
        assert all(thread.is_alive() for thread in mock._threads)
        assert mock.health.failed_steps["estimator"] >= 90  # one a predict step, 100 a second
    said = [line for line in lines if "the estimator failed" in line]
    assert len(said) == 1 and "ValueError: cannot convert" in said[0], lines


def _boom(*args, **kwargs):
    raise ValueError("a step of the mock's that fails")


@pytest.mark.parametrize("part, owner, step", [
    ("flight controller", "stabilizer", "step"),
    ("lighthouse deck", "lighthouse", "_true_angles"),  # inside a frame, once it is scheduled
    ("uSD deck", "usd", "advance"),
])
def test_a_failing_simulation_step_is_skipped_told_once_and_the_rest_goes_on(
        tmp_path, monkeypatch, part, owner, step):
    lines = []
    cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path, health=Health(lines.append))
    calls = []
    monkeypatch.setattr(getattr(cf, owner), step, lambda *a: (calls.append(cf.t), _boom()))
    _run(cf, 2.0)
    assert cf.t == 2.0
    assert cf.health.failed_steps == {part: len(calls)}  # each failed step counted
    assert calls[-1] > 1.9  # and the part tried again at each of its steps, up to the end
    assert len(lines) == 1 and f"the {part} failed" in lines[0] and "a step of the mock's" in lines[0]
    if part != "flight controller":
        assert len(calls) < 2.0 * RATE_HZ
        assert cf._next_step > 2.0  # the stabilizer went on
    if part != "lighthouse deck":
        assert cf.lighthouse.last_frame_s > 1.9  # and the deck


def test_a_failing_step_that_would_come_again_at_once_stops_its_part_only(tmp_path):
    """A part whose failing step leaves its schedule where it was would fail at that instant for
    ever (and time would never move on): stopped until the Crazyflie reboots, and said."""
    scene = load(DEFAULT_SCENE)
    scene.mocap.rate_hz = 0  # its next frame: 1 / 0
    lines = []
    cf = SimCrazyflie(scene, tmp_path, health=Health(lines.append))
    cf.set_param("activeMarker.mode", 1)  # the LEDs lit: the motion capture records
    _run(cf, 1.0)
    assert cf.t == 1.0 and cf.health.failed_steps == {"motion capture": 1}
    assert len(lines) == 2 and "ZeroDivisionError" in lines[0] and "stopped until" in lines[1]
    assert cf.lighthouse.last_frame_s > 0.9


def test_the_mock_says_once_when_its_simulation_falls_behind_real_time(tmp_path):
    """Driven as the service loop drives it, on the test's clock: a machine on which each
    simulated second takes three seconds is behind once (one line, one count), however many
    rounds that lasts; caught up, and behind again, is a second time."""
    clock, lines = ManualClock(), []
    server = MockServer(card=tmp_path / "card", clock=clock, health=Health(lines.append))
    advance, cost = server.cf.advance, {"s": 0.0}  # wall seconds one simulated second takes

    def costly(t_end: float) -> None:
        clock.t += cost["s"] * (t_end - server.cf.t)
        advance(t_end)

    server.cf.advance = costly

    def run(seconds: float, cost_s: float) -> None:
        cost["s"], end = cost_s, clock.t + seconds
        while clock.t < end:
            clock.t += IDLE_WAKE_S  # the loop's wait for requests
            catch_up([server])

    run(0.5, 0.0)
    assert server.behind_count == 0 and lines == []
    run(1.5, 3.0)
    assert server.behind_count == 1 and len(lines) == 1 and "behind real time" in lines[0]
    assert server.sim_time() - server.cf.t > 0.5  # it is: a second of simulated time to catch up
    run(2.0, 0.0)
    assert not server.health.behind and server.behind_count == 1  # caught up, nothing more said
    assert server.sim_time() - server.cf.t < 0.1
    run(1.5, 3.0)
    assert server.behind_count == 2 and len(lines) == 2
