"""Firmware 2026.08's Lighthouse core (lhlink.estimate.lighthouse_core_v2): its rules one by one
against known truth, the mock's 2026.08 deck running it, and the offline replays of such a
mock's log reproducing what it logged."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from support import make_system
from lhlink.errors import EstimatorInputError
from lhlink.estimate import measurement, replay_v2
from lhlink.estimate.constants import LH2, SENSOR_POSITIONS_M, lh2_plane_tilt
from lhlink.estimate.ekf import Ekf, EkfParams
from lhlink.estimate.ekf_replay import replay_ekf
from lhlink.estimate.lighthouse_core_v2 import (
    RAND_MAX, STATUS_MISSING_DATA, STATUS_NOT_RECEIVING, STATUS_TO_ESTIMATOR, V1,
    LighthouseCoreV2, NewlibRand, Position, PulseResult, SweepAngle, Throttle, YawError,
    find_other_base_station, trigger, yaw_error)
from lhlink.estimate.registry import DATASET_BUILD
from lhlink.estimate.series import onboard
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, load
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
TEST_EVENTS = ("lhAngle", "lhUartFrame", "lhCrossingBeam", "estSweepAngle", "estYawError",
               "estPosition")
"""Event ids for these tests' card (the builds' own link orders are protocol.events')."""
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
SETTLED_MS = 2000  # the filter's first seconds from reset, left out of the comparison


def _record(tmp_path, build: str, method: int):
    (tmp_path / "config.txt").write_text(CONFIG)
    scene = load(DEFAULT_SCENE)
    scene.gyro_std_dps = scene.acc_std_g = 0.0  # the log's IMU samples are then the filter's
    cf = SimCrazyflie(scene, tmp_path, build=build)
    cf.usd.event_ids = {name: i for i, name in enumerate(TEST_EVENTS)}
    cf.usd.mount()
    cf.set_param("lighthouse.method", method)
    cf.usd.set_logging(1, cf.cf_us(0))
    cf.advance(SECONDS)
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


@pytest.fixture(scope="module")
def method_1(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("m1"), FIRMWARE_RELEASE, 1)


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


def test_the_offline_ekf_reproduces_the_logged_estimates_as_closely_as_2021s(method_1, tmp_path):
    _, log, _ = method_1
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    ours = _replay_vs_logged(log, system)
    _, log_2021, _ = _record(tmp_path, DATASET_BUILD, 1)
    theirs = _replay_vs_logged(log_2021, system)
    for got in (ours, theirs):  # the same bound for both builds: 10 um median, 0.1 mm at most
        assert got[0] < 1e-5 and got[1] < 1e-4, (ours, theirs)


def test_the_offline_ekf_works_the_yaw_errors_out_when_none_were_logged(method_1):
    _, log, _ = method_1
    system = LighthouseSystem.from_config(load(DEFAULT_SCENE).system)
    # one logged yaw error after each station frame's sweeps
    assert replay_v2.measurements(log, system).frame_end.sum() == len(log["estYawError"])
    without = replace(log, events={k: v for k, v in log.events.items() if k != "estYawError"})
    assert not replay_v2.measurements(without, system).yaw_logged
    median, largest = _replay_vs_logged(without, system)
    assert median < 1e-5 and largest < 1e-4


def test_method_0_logs_positions_the_replay_computes_again_exactly(tmp_path):
    cf, log, values = _record(tmp_path, FIRMWARE_RELEASE, 0)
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
    three = LighthouseSystem(system.system_type, system.origins, system.rotations,
                             system.calibrations, system.valid | (np.arange(16) == 2))
    with pytest.raises(EstimatorInputError, match="which pair made an estimate"):
        replay_v2.crossing_beam(usdlog.loads(writer.finish()), three)
