"""Estimators: the calibration, rays and measurement model against known truth and the real logs."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import DATASET, needs_dataset
from lhlink.errors import EstimatorInputError
from lhlink.estimate import calibration, crossing_beam, geometry, measurement
from lhlink.estimate.arm_math import arm_cos_f32, arm_sin_f32
from lhlink.estimate.constants import LH1, LH2, SENSOR_POSITIONS_M
from lhlink.estimate.replay import compare, recorded_cycles, replay
from lhlink.estimate.system import LighthouseSystem
from protocol import system_config, usdlog
from protocol.lighthouse_mem import Calibration, Geometry, SweepCalibration


def make_system(system_type: int, calibrated: bool = True, seed: int = 3) -> LighthouseSystem:
    """Two stations looking down at the origin from 2-3 m, with LH-like calibrations."""
    rng = np.random.default_rng(seed)
    geos, cals = {}, {}
    for sid, (x, y) in enumerate([(-2.0, -0.5), (0.5, -2.5)]):
        origin = np.array([x, y, 2.8])
        forward = -origin / np.linalg.norm(origin)  # rotor x axis points at the origin
        left = np.cross([0, 0, 1], forward)
        left /= np.linalg.norm(left)
        rotation = np.column_stack([forward, left, np.cross(forward, left)])
        geos[sid] = Geometry(origin, rotation, True)
        sweeps = tuple(SweepCalibration(*(rng.normal(0, 0.01, 7) if calibrated else np.zeros(7)))
                       for _ in range(2))
        cals[sid] = Calibration(sweeps, sid, True)
    return LighthouseSystem.from_config(system_config.SystemConfig(system_type, geos, cals))


def test_arm_sine_is_the_table_approximation():
    x = np.linspace(-7, 7, 10001, dtype=np.float32)
    assert np.abs(arm_sin_f32(x) - np.sin(x.astype(np.float64))).max() < 2e-5
    assert np.abs(arm_cos_f32(x) - np.cos(x.astype(np.float64))).max() < 2e-5
    grid = (2 * np.pi * np.arange(0, 512, 7) / 512).astype(np.float32)
    assert np.abs(arm_sin_f32(grid) - np.sin(grid.astype(np.float64))).max() < 1e-6


@pytest.mark.parametrize("system_type", [LH1, LH2])
def test_correction_inverts_the_distortion(system_type):
    rng = np.random.default_rng(system_type)
    ideal = rng.uniform(-0.6, 0.6, (500, 2))
    calib = rng.normal(0, 0.005, (500, 2, 7))
    distorted = calibration.ideal_to_distorted(ideal, calib, system_type, np.float64)
    back = calibration.correct(distorted, calib, system_type, np.float64)
    # the firmware stops once an update is below 5e-4 rad: the residual is far smaller
    assert np.abs(back - ideal).max() < 2e-5
    assert np.abs(distorted - ideal).max() > 1e-3  # the test did distort


@pytest.mark.parametrize("system_type", [LH1, LH2])
def test_crossing_beam_finds_a_known_point(system_type):
    system = make_system(system_type, calibrated=False)
    truth = np.array([[0.3, -0.2, 0.4], [-0.5, 0.6, 1.2]])
    sensors = truth[:, None, :] + SENSOR_POSITIONS_M.astype(np.float64)
    state = np.zeros((2, 4, 2, 2))
    for k, sid in enumerate((0, 1)):
        for sweep in (0, 1):
            state[:, :, k, sweep], _, _ = measurement.predict(
                sensors, np.zeros(3), system, sid, sweep, dtype=np.float64)
    pos, delta, ok = crossing_beam.estimate(state, system, (0, 1), np.float64)
    # float32-stored rotations are orthonormal only to ~1e-7: a micron at these ranges
    assert ok.all() and np.abs(pos - truth).max() < 1e-6 and delta.max() < 1e-6


def test_parallel_rays_are_refused():
    origin = np.zeros(3)
    ray = np.array([1.0, 0, 0])
    _, _, ok = geometry.intersect(origin, ray, origin + [0, 1, 0], ray)
    assert not ok


@pytest.mark.parametrize("system_type", [LH1, LH2])
@pytest.mark.parametrize("sweep", [0, 1])
def test_jacobian_matches_finite_differences(system_type, sweep):
    system = make_system(system_type, calibrated=False)
    rng = np.random.default_rng(sweep)
    pos = rng.uniform(-0.5, 0.5, (50, 3)) + [0, 0, 0.5]
    sensor = SENSOR_POSITIONS_M[rng.integers(0, 4, 50)].astype(np.float64)
    angle, jac, ok = measurement.predict(pos, sensor, system, 1, sweep, dtype=np.float64)
    assert ok.all()
    h = 1e-6
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        up, _, _ = measurement.predict(pos + step, sensor, system, 1, sweep, dtype=np.float64)
        down, _, _ = measurement.predict(pos - step, sensor, system, 1, sweep, dtype=np.float64)
        assert np.allclose(jac[:, axis], (up - down) / (2 * h), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("system_type", [LH1, LH2])
def test_predicted_angles_are_the_calibration_models(system_type):
    system = make_system(system_type, calibrated=True)
    rng = np.random.default_rng(7)
    pos = rng.uniform(-0.5, 0.5, (40, 3))
    station = 0
    pred = np.stack([measurement.predict(pos, np.zeros(3), system, station, s, dtype=np.float64)[0]
                     for s in (0, 1)], axis=-1)
    # the ideal angle pair of each point, distorted by the station's calibration
    local = (pos - system.origins[station]) @ system.rotations[station].astype(np.float64)
    if system_type == LH1:
        ideal = np.stack([np.arctan2(local[:, 1], local[:, 0]), np.arctan2(local[:, 2], local[:, 0])], -1)
    else:
        ideal = np.stack([measurement.ideal_angles(local, LH2, s) for s in (0, 1)], -1)
    calib = np.broadcast_to(system.calibrations[station], (40, 2, 7))
    expected = calibration.ideal_to_distorted(ideal, calib, system_type, np.float64)
    assert np.abs(pred - expected).max() < 1e-9


def _crossing_beam_logs():
    return sorted(DATASET.glob("*crossingBeam*/log[0-9][0-9]")) if DATASET else []


@needs_dataset
@pytest.mark.parametrize("path", _crossing_beam_logs(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_replay_reproduces_the_onboard_pipeline(path):
    log = usdlog.decode(path)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    report = compare(replay(log, system), log)
    # every paired sweep is bit-faithful; a lone sweep's partner is not in the log (see notes)
    assert report["corrected_angle"]["frac_within_1e-6"] >= 0.995
    beam = report["crossing_beam"]
    assert beam["oracle"]["frac_within_1e-5"] >= 0.99
    assert beam["oracle"]["delta_frac_within_1e-5"] >= 0.99
    assert abs(beam["replayed_count"] - beam["onboard_count"]) <= 0.02 * beam["onboard_count"]


@needs_dataset
def test_paired_sweeps_are_bit_faithful():
    path = DATASET / "lh1_crossingBeam_flight" / "log00"
    log = usdlog.decode(path)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    a = log["lhAngle"]
    corrected = replay(log, system).corrected
    s, b, w = a["sensor"], a["basestation"], a["sweep"]
    pair = (s[1:] == s[:-1]) & (b[1:] == b[:-1]) & (w[:-1] == 0) & (w[1:] == 1)
    paired = np.zeros(len(s), bool)
    paired[:-1] |= pair
    paired[1:] |= pair
    err = np.abs(corrected - a["correctedAngle"])[paired]
    assert (err <= 1e-6).mean() >= 0.9999


@needs_dataset
def test_contradicting_system_type_is_refused():
    log = usdlog.decode(DATASET / "lh2_crossingBeam_flight" / "log01")
    wrong = LighthouseSystem.from_config(
        system_config.load(DATASET / "lh1_crossingBeam_flight" / "system-config.yaml"))
    with pytest.raises(EstimatorInputError, match="LH1 but the log was recorded with LH2"):
        replay(log, wrong)


def test_log_without_angles_is_refused():
    et = usdlog.EventType(0, "activeMarkerModeChanged", (usdlog.Field("mode", "B"),))
    writer = usdlog.LogWriter(2, (et,))
    writer.add("activeMarkerModeChanged", 5, [1])
    with pytest.raises(EstimatorInputError, match="no lhAngle"):
        replay(usdlog.decode(writer.finish()), make_system(LH2))


@needs_dataset
@pytest.mark.parametrize("folder", ["lh1_crossingBeam_jitter", "lh1_crossingBeam_flight"])
def test_live_arrival_rule_matches_the_logged_estimates(folder):
    # LH1 only: an LH2 log holds consumed frames with stale repeats, not the arrival
    # sequence, so it cannot check LH2's pairing rule (see the notes)
    from lhlink.estimate.live import LiveCrossingBeam
    path = sorted((DATASET / folder).glob("log[0-9][0-9]"))[0]
    log = usdlog.decode(path)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    live = LiveCrossingBeam(system, max_rate_hz=None)  # the log is already thinned onboard
    frames = [(t, sid, raw) for _, stations in recorded_cycles(log) for sid, t, raw in stations]
    out = [e for f in frames if (e := live.feed(*f)) is not None]
    cb = log["lhCrossingBeam"]
    assert abs(len(out) - len(cb)) <= 0.02 * len(cb)
    logged = np.stack([cb["x"], cb["y"], cb["z"]], -1)
    pos = np.array([e.position for e in out])
    # each live estimate equals the logged one nearest in time
    nearest = np.abs(cb["timestamp"][None, :] - np.array([e.t_ms for e in out])[:, None]).argmin(1)
    assert np.median(np.linalg.norm(pos - logged[nearest], axis=1)) < 1e-5


def test_live_lh2_thinning_caps_the_rate():
    from lhlink.estimate.live import LiveCrossingBeam
    system = make_system(LH2, calibrated=False)
    live = LiveCrossingBeam(system, max_rate_hz=50, rng=np.random.default_rng(1))
    kept = sum(live._keep(t * 5.0, 0) for t in range(2000))  # 200 frames/s for 10 s
    assert 400 <= kept <= 600


@pytest.mark.parametrize("system_type", [LH1, LH2])
def test_scalar_model_is_the_vectorised_model(system_type):
    rng = np.random.default_rng(system_type + 10)
    points = rng.uniform([1.0, -1.0, -1.0], [3.0, 1.0, 1.0], (200, 3))
    for sweep in (0, 1):
        calib = rng.normal(0, 0.01, 7)
        tilt = float(measurement.plane_tilt(system_type, sweep, np.float64))
        one = calibration.scalar_model(system_type, calib, tilt)
        x, y, z = points.T.astype(np.float32)
        if system_type == LH2:
            many = calibration.model_lh2(x, y, z, np.float32(tilt), calib, np.float32)
        else:
            many = calibration.model_lh1(x, y, z, calib, np.float32)
        mine = np.array([one(*p) for p in points])
        assert np.abs(mine - many).max() < 2e-6  # float64 against float32 arithmetic
