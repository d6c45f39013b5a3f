"""Estimators: the calibration, rays and measurement model against known truth and the real logs."""
from __future__ import annotations

import numpy as np
import pytest

from support import DATASET, dataset_logs, kinds_of_angles_log, log_id, make_system
from lhlink.errors import EstimatorInputError
from lhlink.estimate import calibration, crossing_beam, measurement, rays
from lhlink.estimate.arm_math import arm_cos_f32, arm_sin_f32
from lhlink.estimate.constants import LH1, LH2, SENSOR_POSITIONS_M
from lhlink.estimate.crossing_beam_replay import compare, lone_sweeps, recorded_cycles, replay
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import system_config, usdlog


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
    _, _, ok = rays.intersect(origin, ray, origin + [0, 1, 0], ray)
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


def _paired(log) -> np.ndarray:
    """Sweeps written with their partner (sweep 0 then 1 of one sensor and station)."""
    return ~lone_sweeps(log)


def _system_of(path) -> LighthouseSystem:
    return LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))


@pytest.mark.dataset
@pytest.mark.parametrize("path", dataset_logs("lh*"), ids=log_id)
def test_replay_reproduces_the_onboard_pipeline(path):
    # the logged correctedAngle and lhCrossingBeam values are the firmware's own outputs
    log = usdlog.load(path)
    system = _system_of(path)
    result = replay(log, system)
    report = compare(result, log, system)
    angles = report["corrected_angle"]
    pairs = angles["pairs"]
    # every written pair is bit-faithful, but where the firmware corrected it from an older
    # sweep 0 of its slot than the one written beside it (a newer one arrived before the write):
    # then the logged correction is that older angle's, which the log holds, bit for bit
    assert pairs["differ"] == 0 and angles["not_comparable"] == 0
    assert pairs["reproduced"] + pairs["from_earlier_sweep0"] == pairs["n"] == _paired(log).sum()
    # a lone sweep lost its partner to the onboard ring buffer: the log cannot say what the
    # firmware corrected it against, so it alone may differ
    lone = angles["lone"]["n"]
    assert lone == (~_paired(log)).sum() and angles["n"] == pairs["n"] + lone
    beam = report["crossing_beam"]
    if beam["onboard_count"]:
        # each lost angle event can cost (or, through its cycle, change) one estimate at most
        slack = 0.01 + lone / beam["onboard_count"]
        assert beam["oracle"]["frac_within_1e-5"] >= 1 - slack
        assert beam["oracle"]["delta_frac_within_1e-5"] >= 1 - slack
        assert abs(beam["replayed_count"] - beam["onboard_count"]) <= slack * beam["onboard_count"]


def test_the_comparison_says_which_angles_the_replay_cannot_reproduce():
    system = make_system(LH1)
    log = usdlog.loads(kinds_of_angles_log(system))
    result = replay(log, system)
    angles = compare(result, log, system)["corrected_angle"]
    assert np.isnan(result.corrected[0])  # nothing says what the slot held before the log
    assert angles["not_comparable"] == 1 and np.isfinite(angles["max_abs_err_rad"])
    assert angles["pairs"] == {"n": 6, "reproduced": 2, "from_earlier_sweep0": 2, "differ": 2}
    assert angles["lone"] == {"n": 2, "reproduced": 1}
    worst = np.abs(np.array([0.5, 0.6]) - result.corrected[6:]).max()  # the pair no rule gives
    assert angles["max_abs_err_rad"] == pytest.approx(worst, abs=1e-6)


def _uart_log(offsets: np.ndarray) -> usdlog.UsdLog:
    fields = tuple(usdlog.Field(n, t) for n, t in (("sensor", "B"), ("basestation", "B"),
                                                    ("offset", "I"), ("timestampFPGA", "I"),
                                                    ("timestamp2FPGA", "I")))
    writer = usdlog.LogWriter(2, (usdlog.EventType(2, "lhUartFrame", fields),))
    for k, offset in enumerate(offsets):
        writer.add("lhUartFrame", 1000 * k, [k % 4, 0, int(offset), k, k])
    return usdlog.loads(writer.finish())


@pytest.mark.parametrize("with_offset, vote", [(0, LH1), (3, LH1), (20, None), (250, LH2)])
def test_frame_evidence_weighs_the_share_of_offsets(with_offset, vote):
    from lhlink.estimate.crossing_beam_replay import infer_system_type
    offsets = np.zeros(1000, np.uint32)
    offsets[np.random.default_rng(0).choice(1000, with_offset, replace=False)] = 12345
    evidence = infer_system_type(_uart_log(offsets), make_system(LH1))
    assert (evidence.frames, evidence.frames_with_offset, evidence.frame_vote) == (
        1000, with_offset, vote)
    assert evidence.system_type == vote and evidence.calibration_vote is None  # no angles logged


@pytest.mark.dataset
def test_an_lh1_log_with_a_few_corrupted_frames_is_still_lh1(tmp_path, capsys):
    from lhlink.cli.main import main
    candidates = [p for p in dataset_logs("lh1_crossingBeam*")
                  if "lhUartFrame" in usdlog.load(p)]
    if not candidates:
        pytest.skip("no LH1 crossing-beam log with raw FPGA frames in this dataset")
    path = min(candidates, key=lambda p: p.stat().st_size)
    log = usdlog.load(path)
    offsets = log["lhUartFrame"].fields["offset"]
    assert not offsets.any()  # LH1 frames carry no beam-word offset
    offsets[:: len(offsets) // 5][:5] = 77_000  # five corrupted frames
    broken = tmp_path / "log00"
    broken.write_bytes(usdlog.dumps(log))
    config = path.parent / "system-config.yaml"
    assert main(["replay", str(broken), "--config", str(config), "--json"]) == 0
    capsys.readouterr()
    lh2_config = min(DATASET.glob("lh2_*/system-config.yaml"), default=None)
    if lh2_config is not None:  # the other way round, it is refused and says why
        assert main(["replay", str(broken), "--config", str(lh2_config)]) == 2
        err = capsys.readouterr().err
        assert "LH2 but the log was recorded with LH1" in err and "frames only" in err


@pytest.mark.dataset
def test_contradicting_system_type_is_refused():
    lh2_logs = [p for p in dataset_logs("lh2_crossingBeam*") if "lhUartFrame" in usdlog.load(p)]
    lh1_configs = sorted(DATASET.glob("lh1_*/system-config.yaml"))
    if not lh2_logs or not lh1_configs:
        pytest.skip("needs an LH2 crossing-beam log with frames and an LH1 config")
    log = usdlog.load(min(lh2_logs, key=lambda p: p.stat().st_size))
    wrong = LighthouseSystem.from_config(system_config.load(lh1_configs[0]))
    with pytest.raises(EstimatorInputError, match="LH1 but the log was recorded with LH2") as e:
        replay(log, wrong)
    assert "FPGA frames carry a beam-word offset" in str(e.value)


def test_log_without_angles_is_refused():
    et = usdlog.EventType(0, "activeMarkerModeChanged", (usdlog.Field("mode", "B"),))
    writer = usdlog.LogWriter(2, (et,))
    writer.add("activeMarkerModeChanged", 5, [1])
    with pytest.raises(EstimatorInputError, match="no lhAngle"):
        replay(usdlog.loads(writer.finish()), make_system(LH2))


@pytest.mark.dataset
@pytest.mark.parametrize("folder", ["lh1_crossingBeam_jitter", "lh1_crossingBeam_flight"])
def test_live_arrival_rule_matches_the_logged_estimates(folder):
    # LH1 only: an LH2 log holds its frames as the firmware consumed them, with stale
    # repeats, not in the order they arrived, so it cannot check LH2's pairing rule
    from lhlink.estimate.live import LiveCrossingBeam
    logs = sorted((DATASET / folder).glob("log[0-9][0-9]")) if (DATASET / folder).is_dir() else []
    if not logs:
        pytest.skip(f"no {folder} in this dataset")
    decoded = {p: usdlog.load(p) for p in logs}
    path = max(logs, key=lambda p: len(decoded[p]["lhCrossingBeam"]))  # the most estimates
    log = decoded[path]
    system = _system_of(path)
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
    sensors = np.array([0.1, -0.1, 0.5]) + SENSOR_POSITIONS_M.astype(np.float64)
    frames = {sid: np.stack([measurement.predict(sensors, np.zeros(3), system, sid, sweep,
                                                 dtype=np.float64)[0] for sweep in (0, 1)], -1)
              for sid in (0, 1)}

    def estimates_per_s(max_rate_hz) -> float:
        live = LiveCrossingBeam(system, max_rate_hz=max_rate_hz, rng=np.random.default_rng(1))
        t = np.arange(4000) * 2.5  # two stations taking turns, 200 frames/s each, for 10 s
        return sum(live.feed(t_ms, k % 2, frames[k % 2]) is not None for k, t_ms in enumerate(t)) / 10

    assert estimates_per_s(None) == pytest.approx(200, abs=1)  # every frame pairs with the last
    assert 25 <= estimates_per_s(50) <= 50  # frames thinned to 50/s per station: at most 50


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
