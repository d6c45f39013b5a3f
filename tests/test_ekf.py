"""The EKF: against simulated truth, against the onboard filter on the shared logs, and its refusals."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from support import DATASET, dataset_scene, folder_of_files, present
from lhlink.analysis.core.metrics import precision
from lhlink.estimate.series import onboard
from lhlink.cli.main import main
from lhlink.errors import EstimatorInputError
from lhlink.estimate.ekf import Ekf, EkfParams
from lhlink.estimate.ekf_replay import replay_ekf
from lhlink.estimate.registry import EKF_REPLAY
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, load
from lhlink.protocol import system_config, usdlog
from references import ACCURACY, PRECISION


def _system(folder):
    return LighthouseSystem.from_config(system_config.load(folder / "system-config.yaml"))


def test_converges_to_the_simulated_truth_from_reset(tmp_path):
    scene = dataset_scene()  # its card logs lhAngle, which the replay reads
    scene.noise.angle_std_rad = scene.noise.occlusion_prob = 0.0
    scene.gyro_std_dps = scene.acc_std_g = 0.0
    shutil.copy(DEFAULT_SCENE.parent / "config.txt", tmp_path)
    cf = SimCrazyflie(scene, tmp_path)
    cf.usd.set_logging(1, cf.cf_us(0))
    cf.advance(5.0)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    log = usdlog.loads(cf.usd.last_closed)
    est = replay_ekf(log, LighthouseSystem.from_config(scene.system), warm_start_s=0)
    truth = scene.motion.position(0.0)
    after = est.t_ms >= est.t_ms[0] + 2000
    err = np.linalg.norm(est.position[after] - truth, axis=1)
    assert err.mean() < 5e-3
    assert np.linalg.norm(truth - [EkfParams().initial_x, EkfParams().initial_y, 0]) > 0.2


def test_scalar_update_pulls_the_state_toward_the_measurement():
    ekf = Ekf(EkfParams(), np.float64)
    h = np.zeros(9)
    h[0] = 1.0
    ekf.scalar_update(h, error=1.0, std=0.1)
    assert 0.99 < ekf.S[0] < 1.0 and ekf.P[0, 0] < 0.01
    assert np.allclose(ekf.P, ekf.P.T)


@pytest.mark.dataset
@pytest.mark.parametrize("key", [k for k in present(ACCURACY) if "kalman" in k] or ["-"])
def test_flight_accuracy_is_the_onboard_filters(key, tmp_path):
    if key == "-":
        pytest.skip("no moving Kalman file with a reference figure in this dataset")
    from lhlink.analysis.folders import analyze_folder
    folder = folder_of_files(tmp_path, [key])
    ours = analyze_folder(folder, estimator=EKF_REPLAY).files[0].accuracy
    theirs = analyze_folder(folder).files[0].accuracy
    assert ours.mean_m <= 1.2 * theirs.mean_m and abs(ours.n - theirs.n) <= 0.02 * theirs.n


@pytest.mark.dataset
@pytest.mark.parametrize("folder", ["lh1_kalman_jitter", "lh2_kalman_jitter"])
def test_stationary_jitter_is_the_onboard_filters(folder):
    # the referenced file with the onboard filter's lowest jitter: where a replay's own
    # noise would show most
    keys = [k for k in present(PRECISION) if k.startswith(folder + "/log")]
    if not keys:
        pytest.skip(f"no referenced log of {folder} in this dataset")
    path = DATASET / min(keys, key=lambda k: PRECISION[k].jitter_mm)
    log = usdlog.load(path)
    est = replay_ekf(log, _system(path.parent))
    ours = precision([est.t_ms], [est.position]).jitter_mm
    ob = onboard(log)
    theirs = precision([ob.t_ms], [ob.position]).jitter_mm
    assert theirs / 1.5 <= ours <= theirs * 1.5


@pytest.mark.dataset
def test_log_without_imu_is_refused(capsys):
    folder = DATASET / "lh1_crossingBeam_jitter"
    if not folder.is_dir():
        pytest.skip("no lh1_crossingBeam_jitter (logged without IMU) in this dataset")
    with pytest.raises(EstimatorInputError, match="no IMU samples"):
        replay_ekf(usdlog.load(folder / "log00"), _system(folder))
    code = main(["replay", str(folder / "log00"), "--config", str(folder / "system-config.yaml"),
                 "--estimator", "ekf"])
    assert code == 2 and "no IMU samples" in capsys.readouterr().err


def test_mock_method_1_runs_the_ekf_live(tmp_path):
    scene = load(DEFAULT_SCENE)
    scene.noise.angle_std_rad = scene.noise.occlusion_prob = 0.0
    scene.gyro_std_dps = scene.acc_std_g = 0.0
    cf = SimCrazyflie(scene, tmp_path)
    cf.params.by_name("lighthouse.method").set(1)
    cf.params.by_name("kalman.resetEstimation").set(1)
    errors = []
    for k in range(40):
        cf.advance(0.1 * (k + 1))
        errors.append(np.linalg.norm(cf.estimate - cf.pose(cf.t)))
    assert errors[0] > 0 and np.mean(errors[20:]) < 5e-3  # within 5 mm after 2 s


@pytest.mark.dataset
def test_tuning_improves_held_out_jitter(monkeypatch):
    from lhlink.analysis import tuning
    # one parameter, one candidate: the mechanics, quickly (``lhlink tune`` runs the full search)
    monkeypatch.setattr(EkfParams, "tunable", lambda self: {"sweep_std_lh1": self.sweep_std_lh1})
    recs = tuning.recordings([DATASET / "lh1_kalman_jitter"])
    if len(recs) < 2:
        pytest.skip("needs two lh1_kalman_jitter recordings")
    train, held = tuning.split(recs)
    assert train == recs[::2] and held == recs[1::2]  # alternate files, by number
    result = tuning.tune(train, held, factors=(2.0,))
    assert result.best["sweep_std_lh1"] == pytest.approx(0.0008)
    assert result.held_out["best"]["jitter_mm"] < result.held_out["defaults"]["jitter_mm"]
    assert result.train["best"]["jitter_mm"] < result.train["defaults"]["jitter_mm"]


def test_the_supervisor_resets_a_state_out_of_bounds_and_lets_nan_pass_as_c_does():
    """kalman_supervisor.c: |position| <= 100 m and |velocity| <= 10 m/s, else the Kalman task
    resets the filter; its comparisons are C's, false for NaN."""
    ekf = Ekf(EkfParams(initial_x=1.5))
    ekf.S[3], ekf.updated = 10.5, True  # body velocity x
    assert ekf.finalize_supervised() and ekf.S[3] == 0 and ekf.position[0] == np.float32(1.5)
    ekf.S[2], ekf.updated = -100.5, True
    assert ekf.finalize_supervised() and ekf.position[2] == 0
    ekf.S[0], ekf.updated = 99.0, True
    assert not ekf.finalize_supervised() and ekf.position[0] == 99.0
    ekf.S[1] = np.nan
    assert ekf.within_bounds()


def test_a_diverged_angle_gives_nan_not_an_exception():
    from lhlink.estimate.arm_math import arm_sin_scalar
    assert all(np.isnan(arm_sin_scalar(x, cos)) for x in (np.nan, np.inf, -np.inf) for cos in (False, True))


@pytest.mark.dataset
def test_the_ekf_replay_of_a_diverging_log_stays_finite_through_the_supervisor(capsys):
    """The LH1 hand-held crossing-beam log's sweeps drive the replayed filter out of bounds;
    without the supervisor its state overflowed to NaN and the replay stopped with a traceback."""
    log_path = DATASET / "lh1_crossingBeam_move" / "log02"
    if not log_path.is_file():
        pytest.skip("real-data test: lh1_crossingBeam_move/log02 is not in the dataset here")
    code = main(["replay", str(log_path), "--config", str(log_path.parent / "system-config.yaml"),
                 "--estimator", "ekf"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "nan" not in out
