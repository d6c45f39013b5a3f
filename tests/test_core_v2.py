"""Firmware 2026.08's Lighthouse core (lhlink.estimate.lighthouse_core_v2): its rules one by one
against known truth, the mock's 2026.08 deck running it (its FPGA frames through 2026.08's pulse
processor, lhlink.estimate.pulse_v2, writing the core's result struct; or ideal sweeps), and the
offline replays of such a mock's log reproducing what it logged."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from support import SCENE_CONFIG, make_config, make_system, run
from lhlink.errors import EstimatorInputError
from lhlink.estimate import measurement, replay_v2
from lhlink.estimate.constants import LH1, LH2, N_SENSORS, SENSOR_POSITIONS_M, lh2_plane_tilt
from lhlink.estimate.ekf import Ekf, EkfParams
from lhlink.estimate.ekf_replay import replay_ekf
from lhlink.estimate.frames import CYCLE_PERIODS, MASK, Frame, PulseProcessor
from lhlink.estimate.lighthouse_core_v2 import (
    RAND_MAX, STATUS_MISSING_DATA, STATUS_NOT_RECEIVING, STATUS_TO_ESTIMATOR, LighthouseCoreV2,
    NewlibRand, Position, SweepAngle, Throttle, YawError, find_other_base_station, trigger,
    yaw_error)
from lhlink.estimate.pulse_v2 import V1, V2, PulseProcessorV2, PulseResult
from lhlink.estimate.registry import (DATASET_BUILD, LH2_FIRMWARE, LH2_FIRMWARE_2026,
                                      pulse_processor)
from lhlink.estimate.series import onboard
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.device.session import SessionOptions, pattern
from lhlink.mock.scene import DEFAULT_SCENE, SCENES, load, standing
from lhlink.protocol import usdlog
from lhlink.protocol.firmware import FIRMWARE_RELEASE
from lhlink.protocol.usdlog import EventType, Field, LogWriter

POSE = np.array([0.3, -0.2, 0.4])


def _raw(system: LighthouseSystem, station: int, position=POSE) -> np.ndarray:
    """The distorted angles ``(sensor, sweep)`` a level deck at ``position`` sees (float32)."""
    sensors = position + SENSOR_POSITIONS_M.astype(np.float64)
    return np.stack([measurement.predict(sensors, np.zeros(3), system, station, sweep,
                                         dtype=np.float64)[0] for sweep in (0, 1)],
                    -1).astype(np.float32)


def _core(system: LighthouseSystem, method: int, pose=None, rand=None):
    got = []
    core = LighthouseCoreV2(enqueue=got.append, kalman_pose=pose, rand=rand)
    core.set_system(system, 0b11, 0b11)
    core.method = method
    core.throttle.max_rate = 10_000  # not thinned unless a test asks
    return core, got


# the pure rules
def test_newlib_rand_gives_the_c_librarys_sequence():
    rand = NewlibRand()
    # newlib's rand() after boot (seed 1): state * 6364136223846793005 + 1, bits 32-62
    assert [rand() for _ in range(3)] == [1481765933, 1085377743, 1270216262]


def test_the_throttle_discards_the_share_over_the_rate_every_100_ms():
    draws = iter([2 ** 30, 2 ** 30 + 1, 0, RAND_MAX])
    throttle = Throttle(rand=lambda: next(draws), max_rate=50)
    # first call at 10 ms: one event in 10 ms is 100/s, twice the rate: half discarded
    assert throttle(10) is False  # rand() must be above the threshold, RAND_MAX * 0.5 = 2^30
    assert throttle.discard_probability == np.float32(0.5) and throttle.threshold == 2 ** 30
    assert throttle(20) is True  # within the 100 ms: the same threshold
    assert throttle(111) is False  # rand() 0 never passes; 2 events in 101 ms: under 50/s
    assert throttle.discard_probability == 0 and throttle.threshold == 0
    assert throttle(112) is True


def test_find_other_base_station_searches_upward_and_station_0_finds_itself():
    r = PulseResult(4)
    r.valid[V1, [0, 2], 0] = 2
    assert find_other_base_station(r.valid, 2, 4) == 0  # 3, then wraps to 0
    assert find_other_base_station(r.valid, 0, 4) == 2
    r.valid[V1, 2, 0] = 0
    assert find_other_base_station(r.valid, 0, 4) == 0  # the firmware's loop reaches itself
    r.valid[V1, 3, 0] = 2
    assert find_other_base_station(r.valid, 3, 4) == 0
    r.valid[V1, 0, 0] = 0
    assert find_other_base_station(r.valid, 3, 4) is None
    assert find_other_base_station(r.valid, 0, 4) == 3
    r.valid[V1, 3, 0] = 0
    assert find_other_base_station(r.valid, 0, 4) is None  # where the firmware spins forever


def test_stale_angles_clear_after_one_rotor_period():
    r = PulseResult(2)
    r.set_lh2(0, np.zeros((4, 2), np.float32), now_us=1_000_000)
    r.clear_stale(1_000_000 + 959000 // 2 // 24)
    assert (r.valid[1, 0] == 2).all()
    r.clear_stale(1_000_000 + 959000 // 2 // 24 + 1)
    assert (r.valid[1, 0] == 0).all()


def test_method_0_crossing_beam_and_its_measurements():
    system = make_system(LH2)
    pose = lambda: (POSE.astype(np.float32), np.eye(3, dtype=np.float32))  # noqa: E731
    core, got = _core(system, 0, pose)
    core.on_angles(0, 1000, _raw(system, 0))
    # station 0 alone pairs with itself: parallel rays, no position; its yaw error all the same
    assert [type(m) for m in got] == [YawError] and core.delta_log == 0
    got.clear()
    core.on_angles(1, 4000, _raw(system, 1))
    assert got == []  # station 1 finds no other (station 0's angles were consumed): it waits
    core.on_angles(0, 21_000, _raw(system, 0))
    assert [type(m) for m in got] == [Position, YawError]
    assert np.abs(np.array(got[0].position) - POSE).max() < 1e-4
    assert got[0].source == 1 and got[0].std == 0.01
    assert np.allclose(core.position_log, got[0].position) and 0 <= core.delta_log < 1e-4
    assert abs(got[1].yaw_error) < 1e-3  # the filter's pose is the truth
    assert trigger(got[0]) == ("estPosition", (1,))
    assert (core.result.valid[:, :2] == 0).all()  # both consumed


def test_method_1_enqueues_each_raw_sweep_with_its_plane_then_a_yaw_error():
    system = make_system(LH2)
    core, got = _core(system, 1)
    raw = _raw(system, 1)
    raw[2] = np.nan  # sensor 2 missed a sweep: its pair is not used
    core.on_angles(1, 5000, raw)
    sweeps = [m for m in got if isinstance(m, SweepAngle)]
    assert len(sweeps) == 6 and all(isinstance(m, SweepAngle) for m in got)  # no filter: no yaw
    t = float(lh2_plane_tilt())
    for m in sweeps:
        assert m.base_station == 1 and m.angle == float(raw[m.sensor, m.sweep])  # raw, not corrected
        assert m.t == (-t if m.sweep == 0 else t) and m.std == 0.001
        assert trigger(m) == ("estSweepAngle", (m.sensor, 1, m.sweep, m.t, m.angle))
    core.enable_estimator = 0  # lighthouse.fwdToEstimator
    got.clear()
    core.on_angles(1, 25_000, _raw(system, 1))
    assert got == []


def test_the_yaw_error_says_how_far_the_filters_yaw_is_off():
    system = make_system(LH2)
    core, _ = _core(system, 1)
    core.on_angles(0, 5000, _raw(system, 0))
    v1 = core.result.corrected[V1, 0]
    truth = yaw_error(v1, system.origins[0], system.rotations[0], POSE.astype(np.float32),
                      np.eye(3, dtype=np.float32))
    assert abs(truth) < 1e-3
    ekf = Ekf(EkfParams(initial_x=POSE[0], initial_y=POSE[1], initial_z=POSE[2], initial_yaw=0.02))
    c, s = np.cos(0.02), np.sin(0.02)
    ekf.R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float32)  # its reference, yawed
    error = yaw_error(v1, system.origins[0], system.rotations[0], ekf.position, ekf.R)
    assert abs(abs(error) - 0.02) < 2e-3
    ekf.update_yaw_error(float(error), 0.01)
    ekf.finalize()
    yaw = np.arctan2(ekf.R[1, 0], ekf.R[0, 0])
    assert abs(yaw) < 0.02  # the update turns the filter toward the truth


def test_status_bitmaps_every_fifth_second():
    system = make_system(LH2)
    core, _ = _core(system, 1)
    core.set_system(system, 0b01, 0b11)  # station 1 has no geometry
    for t_ms in (10, 20, 100, 150):
        core.frame(t_ms)
        core.on_angles(0 if t_ms % 20 else 1, t_ms * 1000, _raw(system, 0))
        core.frame_done(t_ms)
    # the first pass (10 ms) published station 0's frame; the next update is due after 210 ms
    assert (core.received, core.active, core.status) == (1, 1, STATUS_TO_ESTIMATOR)
    core.frame_done(211)
    assert (core.received, core.active, core.status, core.available) == (3, 1, STATUS_TO_ESTIMATOR, 15)
    core.set_system(system, 0, 0b11)
    core.on_angles(0, 250_000, _raw(system, 0))
    core.frame_done(412)
    assert (core.received, core.active, core.status) == (1, 0, STATUS_MISSING_DATA)
    core.idle(1412)  # sync frames only: the second clears every angle
    core.idle(2412)
    assert (core.received, core.status) == (0, STATUS_NOT_RECEIVING)
    assert (core.result.valid == 0).all()


def test_calibration_from_the_air_sets_confirmed_and_updated_bits():
    core = LighthouseCoreV2()
    assert core.use_calibration_data(2, 7, True, 0, False)  # new: store it, nothing replaced
    assert (core.calib_confirmed, core.calib_updated) == (0b100, 0)
    assert core.use_calibration_data(1, 7, True, 5, True)  # replaces a valid one
    assert not core.use_calibration_data(3, 7, True, 7, True)  # the same: confirmed only
    assert (core.calib_confirmed, core.calib_updated) == (0b1110, 0b10)
    core.calib_status_reset = 1  # lighthouse.bsCalibReset
    core.update_system_status(1000)
    assert core.calib_updated == 0 and core.calib_status_reset == 0


# the mock's 2026.08 deck, and the offline replays of its logs
CONFIG = """1
8192
log
0
on:fixedFrequency
100
1
stateEstimate.x
stateEstimate.y
stateEstimate.z
sys.isFlying
gyro.x
gyro.y
gyro.z
acc.x
acc.y
acc.z
on:lhAngle
on:lhUartFrame
on:lhCrossingBeam
on:estSweepAngle
on:estYawError
on:estPosition
lighthouse.x
lighthouse.y
lighthouse.z
lighthouse.delta
""" + "".join(name + "\n" for name in replay_v2.CROSSING_BEAM_ANGLES)
SECONDS = 6.0
FOUR_STATIONS = SCENES / "four-stations.yaml"  # the packaged room, max_n_bs 4
SETTLED_MS = 2000  # the filter's first seconds from reset, left out of the comparison


LEVELS = ("firmware", "ideal")
"""The deck's two levels: the FPGA's frames through the build's pulse processor (the scene's
default), or every sweep a sensor sees as an angle."""


def _record(tmp_path, build: str, method: int, processor: str = "firmware",
            scene_name=DEFAULT_SCENE, seconds: float = SECONDS, fly: bool = False, spy=None):
    """A recording of ``seconds`` with the IMU noise off (the filter's inputs are then the
    samples the card logs: see lhlink.estimate.ekf_replay), standing or, with ``fly``, taking
    off into the first leg of ``--fly sweep``'s pattern; ``spy(cf)`` before it starts."""
    (tmp_path / "config.txt").write_text(CONFIG)
    scene = load(scene_name)
    scene.gyro_std_dps = scene.acc_std_g = 0.0
    scene.pulse_processor = pulse_processor(processor, LH2)
    cf = SimCrazyflie(scene, tmp_path, build=build)
    if spy is not None:
        spy(cf)
    cf.usd.mount()
    cf.set_param("lighthouse.method", method)
    cf.usd.set_logging(1, cf.cf_us(0))
    if fly:
        cf.advance(0.3)
        cf.stabilizer.planner.takeoff(cf.t, SessionOptions.height_m, 0.0, False, 1.0)
        cf.advance(1.4)
        first = pattern("sweep", SessionOptions.box, np.random.default_rng(0))[0]
        cf.stabilizer.planner.go_to(cf.t, False, False, first.tolist(), 0.0, 2.0)
    cf.advance(seconds)
    values = {v.name: v.get() for v in cf.logvars.items if v.group == "lighthouse"}
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    return cf, usdlog.loads(cf.usd.last_closed), values


def _replay_vs_logged(log, system) -> tuple[float, float]:
    """Median and largest distance of the offline EKF to the logged stateEstimate, settled."""
    est = replay_ekf(log, system, warm_start_s=0)
    logged = onboard(log)
    at = np.stack([np.interp(est.t_ms, logged.t_ms, logged.position[:, k]) for k in range(3)], -1)
    d = np.linalg.norm(est.position - at, axis=1)[est.t_ms >= est.t_ms[0] + SETTLED_MS]
    return float(np.median(d)), float(d.max())


@pytest.fixture(scope="module", params=LEVELS)
def method_1(request, tmp_path_factory):
    return _record(tmp_path_factory.mktemp("m1"), FIRMWARE_RELEASE, 1, request.param)


def test_a_2026_08_deck_logs_its_sweeps_and_none_of_the_2021_events(method_1):
    cf, log, values = method_1
    for name in ("lhAngle", "lhUartFrame", "lhCrossingBeam", "estPosition"):
        assert name not in log
    sweeps, yaws = log["estSweepAngle"], log["estYawError"]
    t = np.float32(lh2_plane_tilt())
    assert set(zip(sweeps["sweepId"], sweeps["t"])) == {(0, -t), (1, t)}
    # one yaw error per station frame the throttle kept: about lh2maxRate's 50 of the 100/s
    assert 40 < len(yaws) / SECONDS < 60 and len(sweeps) <= 8 * len(yaws)
    assert set(sweeps["baseStationId"]) == {0, 1}
    # the log group's live values, as 2026.08 defines them
    assert values["rawAngle0x"] == 0.0 and values["rawAngle0xlh2"] != 0.0  # LH2: V1 raw unused
    assert values["angle0x"] != 0.0 and values["angle1y_3"] != 0.0 and values["angle0x_0lh2"] != 0
    assert (values["bsAvailable"], values["bsReceive"], values["bsActive"]) == (15, 3, 3)
    assert (values["bsGeoVal"], values["bsCalVal"], values["status"]) == (3, 3, 2)
    assert 0.3 < values["disProb"] < 0.7 and values["comSync"] == 1
    assert cf.params.by_name("lighthouse.bsAvailable").get() == 15
    assert np.linalg.norm(cf.estimate - cf.pose(cf.t)) < 2e-3


@pytest.fixture(scope="module")
def replayed_2021(tmp_path_factory):
    """How closely the offline EKF follows a 2021 mock's logged estimates (its lhAngle path)."""
    _, log, _ = _record(tmp_path_factory.mktemp("m1-2021"), DATASET_BUILD, 1)
    return _replay_vs_logged(log, LighthouseSystem.from_config(load(DEFAULT_SCENE).system))


def test_the_offline_ekf_reproduces_the_logged_estimates_as_closely_as_2021s(method_1,
                                                                              replayed_2021):
    _, log, _ = method_1
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    ours = _replay_vs_logged(log, system)
    for got in (ours, replayed_2021):  # the same bound for both builds: 10 um median, 0.1 mm max
        assert got[0] < 1e-5 and got[1] < 1e-4, (ours, replayed_2021)


def test_the_offline_ekf_follows_a_four_station_flight_as_closely(tmp_path):
    """The identity bound in the four-station room, flying: the filter's every input is in the
    log (sweeps and yaw errors in the order the Kalman task took them, each in the pass after
    its time; the IMU sample of each prediction; sys.isFlying). With the IMU noise on it cannot
    hold: the card's sample is another draw than the filter's (as on a Crazyflie, whose filter
    averages the ten 1 kHz samples between predictions, of which the log holds one)."""
    cf, log, _ = _record(tmp_path, FIRMWARE_RELEASE, 1, scene_name=FOUR_STATIONS, seconds=4.5,
                         fly=True)
    assert set(log["estSweepAngle"]["baseStationId"]) == {0, 1, 2, 3}
    flying = log["fixedFrequency"]["sys.isFlying"]
    assert flying[0] == 0 and flying[-1] == 1  # it took off while recording
    track = onboard(log).position
    assert track[-1, 2] > 0.5 and np.linalg.norm(track[-1, :2] - track[0, :2]) > 0.3
    system = LighthouseSystem.from_config(load(FOUR_STATIONS).system)
    median, largest = _replay_vs_logged(log, system)
    assert median < 1e-5 and largest < 1e-4, (median, largest)


def test_the_offline_ekf_works_the_yaw_errors_out_when_none_were_logged(method_1):
    _, log, _ = method_1
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    # one logged yaw error after each station frame's sweeps
    assert replay_v2.measurements(log, system).frame_end.sum() == len(log["estYawError"])
    without = replace(log, events={k: v for k, v in log.events.items() if k != "estYawError"})
    assert not replay_v2.measurements(without, system).yaw_logged
    median, largest = _replay_vs_logged(without, system)
    assert median < 1e-5 and largest < 1e-4


def test_lhlink_replay_of_a_method_0_log_finds_every_logged_position_again(tmp_path, capsys):
    _, log, _ = _record(tmp_path, FIRMWARE_RELEASE, 0)
    (tmp_path / "log00").write_bytes(usdlog.dumps(log))
    code, out, _ = run(capsys, "replay", tmp_path / "log00", "--config", SCENE_CONFIG, "--json")
    r = json.loads(out)
    assert code == 0 and r["firmware"] == FIRMWARE_RELEASE
    cb = r["crossing_beam"]
    assert cb["replayed_count"] == cb["onboard_count"] == cb["identical"] == len(log["estPosition"])


def _spy_pairs(pairs: list):
    """A ``spy`` for :func:`_record` that lists the pair (station completed, the other) of each
    position the 2026.08 core enqueues."""
    def spy(cf):
        core = cf.lighthouse.core
        estimate, enqueue = core._estimate_crossing_beams, core.enqueue
        current = []

        def estimating(bs1, bs2):
            current[:] = [(bs1, bs2)]
            estimate(bs1, bs2)

        def enqueued(m):
            if isinstance(m, Position):
                pairs.append(current[0])
            enqueue(m)
        core._estimate_crossing_beams, core.enqueue = estimating, enqueued
    return spy


def test_a_four_station_method_0_flight_is_computed_again_where_stations_0_and_1_made_it(
        tmp_path, capsys):
    """findOtherBaseStation pairs each station with the next valid one, so in four stations most
    estimates come from pairs whose angles the log does not hold: each of stations 0 and 1's is
    computed again bit for bit, every other one is counted as not computable, none refused."""
    pairs: list = []
    _, log, _ = _record(tmp_path, FIRMWARE_RELEASE, 0, scene_name=FOUR_STATIONS, seconds=4.0,
                        fly=True, spy=_spy_pairs(pairs))
    e = log["estPosition"]
    assert len(pairs) == len(e) > 40  # every estimate the core made is logged
    ours = np.array([set(p) == {0, 1} for p in pairs])  # (0, 1), and (1, 0) when 2 and 3 had none
    assert 5 < ours.sum() < len(e) // 2 and {2, 3} <= set().union(*pairs)
    system = LighthouseSystem.from_config(load(FOUR_STATIONS).system)
    replayed = replay_v2.crossing_beam(log, system)
    logged = np.stack([e["lighthouse.x"], e["lighthouse.y"], e["lighthouse.z"]], -1)
    assert np.array_equal(replayed.position[ours].astype(np.float32), logged[ours])
    assert np.array_equal(replayed.delta[ours].astype(np.float32), e["lighthouse.delta"][ours])
    check = replay_v2.crossing_beam_check(log, system, replayed)
    assert (check.identical, check.differ + check.uncomputed) == (ours.sum(), (~ours).sum())
    assert check.other_stations == (2, 3)
    (tmp_path / "log00").write_bytes(usdlog.dumps(log))
    code, out, err = run(capsys, "replay", tmp_path / "log00", "--config",
                         SCENES / "four-stations-system-config.yaml")
    assert code == 0 and not err and out.count("\n") == 1
    assert f": {len(e)} logged, {ours.sum()} computed again bit for bit; {(~ours).sum()} not " \
           "computable again: the log holds no angles of stations 2, 3" in out


@pytest.mark.parametrize("processor", LEVELS)
def test_method_0_logs_positions_the_replay_computes_again_exactly(tmp_path, processor):
    cf, log, values = _record(tmp_path, FIRMWARE_RELEASE, 0, processor)
    assert "estSweepAngle" not in log and "lhCrossingBeam" not in log
    e = log["estPosition"]
    assert set(e["source"]) == {1} and len(e) > 10 * SECONDS
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    replayed = replay_v2.crossing_beam(log, system)
    logged = np.stack([e["lighthouse.x"], e["lighthouse.y"], e["lighthouse.z"]], -1)
    assert np.array_equal(replayed.position.astype(np.float32), logged)
    assert np.array_equal(replayed.delta.astype(np.float32), e["lighthouse.delta"])
    assert np.abs(logged - cf.pose(0.0)).max() < 1e-3
    # method 0 feeds the filter the positions: its estimate follows them
    assert np.linalg.norm(cf.estimate - cf.pose(cf.t)) < 2e-3


@pytest.mark.parametrize("processor", LEVELS)
def test_an_lh1_room_keeps_its_angles_for_the_crossing_beam(tmp_path, processor):
    """clearStaleAnglesAfterTimeout is pulse_processor_v2.c's: LH1 angles (which never set
    lastUsecTimestamp) are not cleared by it, so station 1's second sweep finds station 0's."""
    scene = standing(make_config(LH1), [0.2, 0.1, 0.0],
                     pulse_processor=pulse_processor(processor, LH1))
    cf = SimCrazyflie(scene, tmp_path, build=FIRMWARE_RELEASE)
    got = []
    cf.lighthouse.measurement_sink = lambda t_us, m: got.append(m)
    cf.set_param("lighthouse.method", 0)
    cf.advance(2.0)
    positions = [m.position for m in got if isinstance(m, Position)]
    assert len(positions) > 20 * 2.0  # LH1's cycles come at 30/s
    assert np.abs(np.array(positions) - [0.2, 0.1, 0.0]).max() < 0.01


# the seam between the deck's pulse processor and the core
def test_the_2026_08_frame_level_runs_its_own_pulse_processor_into_the_cores_struct(tmp_path):
    """The deck's build picks the processor of the scene's name (pulse_processor_v2.c on
    2026.08, for the core's stations); it writes the core's result struct, clears stale angles
    there once a frame (handleAngles), and is kept across Lighthouse memory writes, as the
    firmware keeps its pulse processor; the 2021 deck renews its own for the new memory."""
    kept = {}
    for build in (FIRMWARE_RELEASE, DATASET_BUILD):
        cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path / build, build=build)
        cf.advance(0.5)
        deck, p = cf.lighthouse, cf.lighthouse._processor
        if build == FIRMWARE_RELEASE:
            assert type(p) is PulseProcessorV2 and p.spec is LH2_FIRMWARE_2026
            assert p.result is deck.core.result and p.max_n_bs == deck.core.n_bs == 4
            cleared, frames = [], []
            deck.core.result.clear_stale = lambda now_us: cleared.append(now_us)
            deck.core.frame_done = lambda now_ms: frames.append(now_ms)
            cf.advance(0.7)
            assert len(cleared) == len(frames) > 100  # once per frame, by the processor alone
        else:
            assert type(p) is PulseProcessor and p.spec is LH2_FIRMWARE
        cf.lighthouse_memory.load({0: cf.scene.system.geometries[0]}, {})  # a geometry upload
        cf.advance(cf.t + 0.1)
        kept[build] = cf.lighthouse._processor is p
    assert kept == {FIRMWARE_RELEASE: True, DATASET_BUILD: False}


def test_a_2026_08_deck_keeps_the_2021_port_for_a_name_its_build_lacks(tmp_path):
    scene = load(DEFAULT_SCENE)
    scene.pulse_processor = pulse_processor("relaxed", LH2)
    cf = SimCrazyflie(scene, tmp_path, build=FIRMWARE_RELEASE)
    cf.advance(1.0)
    assert type(cf.lighthouse._processor) is PulseProcessor
    assert cf.lighthouse.core.received == 0b11  # its angles reach the core


def _sweep(channel: int, ts0: int, first: bool, ticks_per_sensor: int = 300) -> list[Frame]:
    """One sweep's four frames, as the FPGA reports them cleanly: every channel decoded, the
    offset on the second frame, the rotor at zero at tick ``ts0``."""
    base = (CYCLE_PERIODS[channel] // 3) * (1 if first else 2) + 1000  # (no angle exactly 0)
    out = []
    for k in range(N_SENSORS):
        tick = ts0 + base + k * ticks_per_sensor
        out.append(Frame(k, channel, base + k * ticks_per_sensor if k == 1 else 0, tick & MASK,
                         tick // 24))
    return out


def test_two_stations_completing_in_one_workspace_reach_the_core_as_the_last_only(tmp_path):
    """Station 0's and station 1's second sweeps one after the other in one workspace: both pair
    and both angles land in the core's struct (calculateAngles), but handleAngles reports only
    the last, so usePulseResult runs for station 1 alone; station 0's angles wait, valid."""
    cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path, build=FIRMWARE_RELEASE)
    deck, core = cf.lighthouse, cf.lighthouse.core
    deck.method = 1
    deck.lh2_max_rate_hz = 10_000  # not thinned
    p = deck._processor = deck._new_processor()
    got = []
    deck.measurement_sink = lambda t_us, m: got.append(m)
    # station 1's second sweep starts 2000 ticks after station 0's last frame (its first sweep,
    # as far after station 0's, makes a workspace of two blocks too, stored unpaired)
    zero0 = 5_000_000
    zero1 = zero0 + CYCLE_PERIODS[0] // 3 * 2 - CYCLE_PERIODS[1] // 3 * 2 + 3 * 300 + 2000
    frames = _sweep(0, zero0, True) + _sweep(0, zero0, False) + _sweep(1, zero1, True) \
        + _sweep(1, zero1, False)
    frames.sort(key=lambda f: f.t_us)
    frames.append(Frame(0, None, 0, (frames[-1].ts + 1_000_000) & MASK, frames[-1].t_us + 40_000))
    for f in frames:
        p.feed(f)
    assert p.pairs == {0: 1, 1: 1} and p.groups_used == 2
    sweeps = [m for m in got if isinstance(m, SweepAngle)]
    assert {m.base_station for m in sweeps} == {1} and len(sweeps) == 2 * N_SENSORS
    assert all(isinstance(m, (SweepAngle, YawError)) for m in got)
    assert core.received_ws == 0b10  # usePulseResult saw station 1 only
    assert (core.result.valid[V2, 0] == 2).all() and (core.result.valid[:, 1] == 0).all()


def test_the_crossing_beam_replay_refuses_what_the_log_cannot_tell(tmp_path):
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    et = EventType(0, "estPosition", (Field("source", "B"),))
    writer = LogWriter(2, (et,))
    writer.add("estPosition", 1000, [1])
    log = usdlog.loads(writer.finish())
    with pytest.raises(EstimatorInputError, match="lacks 16 of the crossing beam's angles"):
        replay_v2.crossing_beam(log, system)
    fields = (Field("source", "B"),) + tuple(Field(n, "f") for n in replay_v2.CROSSING_BEAM_ANGLES)
    writer = LogWriter(2, (EventType(0, "estPosition", fields),))
    writer.add("estPosition", 1000, [1] + [0.1] * 16)
    without_1 = LighthouseSystem(system.system_type, system.origins, system.rotations,
                                 system.calibrations, system.valid & (np.arange(16) != 1))
    with pytest.raises(EstimatorInputError, match="the config has no station 1"):
        replay_v2.crossing_beam(usdlog.loads(writer.finish()), without_1)
