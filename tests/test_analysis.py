"""Analysis: the README's reference figures on the shared dataset, and known truth on synthetic data."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import DATASET, needs_dataset
from lhlink.analysis import alignment
from lhlink.analysis.dataset import analyze_folder
from lhlink.analysis.metrics import precision
from lhlink.analysis.series import CROSSING_BEAM, EstimateSeries
from lhlink.cli.main import main
from protocol import tum
from protocol.mocap import Mocap

TABLE3 = {  # README: freq mean, freq std, jitter mm, samples, mocap jitter mm
    "lh1_crossingBeam_jitter": (29.89, 3.06, 0.524, 1278, 0.091),
    "lh1_kalman_jitter": (101.08, 3.34, 3.453, 4466, 0.084),
    "lh2_crossingBeam_jitter": (35.99, 17.47, 0.234, 824, 0.044),
    "lh2_kalman_jitter": (101.06, 3.58, 0.690, 4465, 0.044),
}
ACCURACY = {  # README: points, mean m
    ("lh2_crossingBeam_move", "log00"): (600, 0.0270),
    ("lh2_crossingBeam_move", "log01"): (633, 0.0238),
    ("lh1_crossingBeam_flight", "log00"): (1524, 0.0158),
    ("lh2_crossingBeam_flight", "log01"): (712, 0.0129),
    ("lh2_kalman_flight", "log01"): (4078, 0.0136),
}


@needs_dataset
@pytest.mark.parametrize("folder", sorted(TABLE3))
def test_table3_matches_the_reference(folder):
    r = analyze_folder(DATASET / folder)
    freq, std, jitter, samples, mocap_jitter = TABLE3[folder]
    assert r.stationary and not r.problems
    assert r.precision.freq_mean_hz == pytest.approx(freq, abs=0.05)
    assert r.precision.freq_std_hz == pytest.approx(std, abs=0.05)
    assert r.precision.jitter_mm == pytest.approx(jitter, abs=0.005)
    assert r.precision.samples == samples
    assert r.mocap_precision.jitter_mm == pytest.approx(mocap_jitter, abs=0.005)


@needs_dataset
@pytest.mark.parametrize("folder, log", sorted(ACCURACY))
def test_accuracy_matches_the_reference(folder, log):
    r = analyze_folder(DATASET / folder)
    assert not r.stationary
    f = next(f for f in r.files if f.name == log)
    points, mean = ACCURACY[folder, log]
    assert mean - 0.002 <= f.accuracy.mean_m <= mean + 0.0002
    assert abs(f.accuracy.n - points) <= 0.01 * points


@needs_dataset
@pytest.mark.parametrize("folder, log", sorted(ACCURACY))
def test_search_is_never_worse_than_the_published_grid(folder, log):
    from lhlink.analysis.dataset import estimates_for
    from lhlink.analysis.series import sync_events
    from protocol import mocap, usdlog
    decoded = usdlog.decode(DATASET / folder / log)
    problem = alignment.Problem(estimates_for(decoded, "onboard", None),
                                mocap.load(DATASET / folder / f"mocap{log[3:]}.npy"),
                                *sync_events(decoded))
    grid_offsets, grid_err = alignment.grid_search(problem)
    offsets, err = alignment.search_offsets(problem)
    assert err <= grid_err
    assert offsets != grid_offsets or err == grid_err


def synthetic_pair(drift=2e-4, latency_ms=(17.0, 12.0), seed=5):
    """A moving Crazyflie seen by both systems, with known frame, clock drift and latency."""
    rng = np.random.default_rng(seed)
    rot = Rotation.from_euler("zyx", [37, 4, -3], degrees=True).as_matrix()
    trans = np.array([0.4, -1.2, 0.05])
    on_s, off_s = 2.0, 32.0  # true times the LEDs switched

    def track(t):
        return np.stack([np.sin(0.7 * t), np.cos(0.5 * t), 1 + 0.3 * np.sin(1.3 * t)], -1)

    t_est = np.sort(rng.uniform(0, 34, 1000))  # true times of the estimates
    cf_clock = lambda t: (1 + drift) * t * 1000 + 5000.0  # noqa: E731 - Crazyflie ms
    est = track(t_est) + rng.normal(0, 1e-4, (len(t_est), 3))
    # mocap runs from LEDs on to off, each frame showing the truth late by a latency
    # that drifts from latency_ms[0] to latency_ms[1]
    t_mc = np.linspace(on_s, off_s, int((off_s - on_s) * 300) + 1)
    late = np.interp(t_mc, [on_s, off_s], np.array(latency_ms) / 1000)
    truth = track(t_mc - late) @ rot.T + trans
    truth[rng.random(len(truth)) < 0.02] = np.nan
    series = EstimateSeries(CROSSING_BEAM, cf_clock(t_est), est, np.zeros(len(t_est)), np.zeros(0))
    mocap = Mocap(t_mc * 1000 + 7.5e6, truth)
    return alignment.Problem(series, mocap, cf_clock(on_s), cf_clock(off_s)), rot, trans


def test_alignment_recovers_frame_drift_and_offsets():
    problem, rot, trans = synthetic_pair()
    offsets, _ = alignment.search_offsets(problem)
    result = alignment.align(problem, offsets)
    # a mocap latency L moves the matching Crazyflie time by -L, on the Crazyflie's clock
    assert offsets[0] == pytest.approx(-17.0 * (1 + 2e-4), abs=1.0)
    assert offsets[1] == pytest.approx(-12.0 * (1 + 2e-4), abs=1.0)
    angle = Rotation.from_matrix(result.rotation @ rot.T).magnitude()
    assert np.degrees(angle) < 0.1
    assert np.abs(result.translation - trans).max() < 1e-3
    assert result.mean_error_m < 1e-3


def test_rigid_transform_agrees_with_scipy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 3))
    true = Rotation.random(random_state=1)
    b = true.apply(a) + [1, 2, 3] + rng.normal(0, 1e-3, (200, 3))
    r, t = alignment.rigid_transform(a, b.T[:, None, :], np.ones((1, 200)))  # (3, k, n)
    ref, _ = Rotation.align_vectors(b - b.mean(0), a - a.mean(0))
    assert np.allclose(r[0], ref.as_matrix(), atol=1e-9)
    assert np.allclose(t[0], [1, 2, 3], atol=1e-3)


def test_jitter_skips_nan_differences_and_pools_files():
    t = [np.arange(5) * 10.0, np.arange(3) * 20.0]
    p = [np.array([[0, 0, 0], [1, 0, 0], [np.nan] * 3, [1, 0, 0], [1, 1, 0]], float) / 1000,
         np.array([[0, 0, 0], [0, 0, 2], [0, 0, 2]], float) / 1000]
    result = precision(t, p)
    # differences kept: 1, 1 (file 1), 2, 0 (file 2) mm
    assert result.samples == 4
    assert result.jitter_mm == pytest.approx(np.sqrt((1 + 1 + 4 + 0) / 4))
    assert result.freq_mean_hz == pytest.approx((100 + 100 + 50 + 50) / 4)


@needs_dataset
def test_cli_handles_missing_inputs_and_writes_outputs(tmp_path, capsys):
    good = tmp_path / "lh2_crossingBeam_flight"
    good.mkdir()
    for name in ("log01", "mocap01.npy", "system-config.yaml"):
        (good / name).symlink_to(DATASET / good.name / name)
    (good / "log02").symlink_to(DATASET / "lh2_crossingBeam_jitter" / "log00")  # no mocap02
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out.json"
    code = main(["analyze", str(good), str(empty), "--json", str(out), "--export-tum",
                 str(tmp_path / "tum"), "--plots", str(tmp_path / "plots")])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert any("mocap02.npy: missing" in line for line in err)
    assert any("empty: no logNN files" in line for line in err)
    report = json.loads(out.read_text())["folders"]
    f = report[good.name]["files"]["log01"]
    assert abs(f["n"] - 712) <= 8 and f["mean_m"] < 0.0131
    assert set(f) >= {"n", "mean_m", "median_m", "p95_m", "max_m", "offsets_ms", "rotation",
                      "translation"}
    assert report[good.name]["table2"]["files"] == 2
    t, pos, _ = tum.loads((tmp_path / "tum" / f"{good.name}_log01_estimate.tum").read_text())
    _, truth, _ = tum.loads((tmp_path / "tum" / f"{good.name}_log01_groundtruth.tum").read_text())
    assert len(t) == f["n"]
    assert np.linalg.norm(pos - truth, axis=1).mean() == pytest.approx(f["mean_m"], abs=1e-6)
    assert (tmp_path / "plots" / "accuracy_boxplot.png").read_bytes()[:4] == b"\x89PNG"


@needs_dataset
def test_log_without_sync_events_is_reported(tmp_path):
    from protocol import usdlog
    log = usdlog.decode(DATASET / "lh2_crossingBeam_jitter" / "log00")
    names = [et.name for et in log.event_types]
    keep = log.record_event != names.index("activeMarkerModeChanged")
    log.events["activeMarkerModeChanged"] = usdlog.decode(
        usdlog.encode(log.slice_records(0, 0)))["activeMarkerModeChanged"]
    log.record_event = log.record_event[keep]
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "log00").write_bytes(usdlog.encode(log))
    shutil.copy(DATASET / "lh2_crossingBeam_jitter" / "mocap00.npy", folder)
    r = analyze_folder(folder)
    assert any("no activeMarkerModeChanged" in p for p in r.problems)
    assert r.files and r.files[0].alignment is None and r.precision.samples > 0


@needs_dataset
def test_replayed_crossing_beam_is_as_accurate_as_onboard():
    onboard_result = analyze_folder(DATASET / "lh2_crossingBeam_flight")
    replayed = analyze_folder(DATASET / "lh2_crossingBeam_flight", estimator="replay-cb")
    a, b = onboard_result.files[0].accuracy, replayed.files[0].accuracy
    assert abs(a.mean_m - b.mean_m) < 1e-4 and abs(a.n - b.n) <= 0.02 * a.n
    assert replayed.precision.samples == pytest.approx(onboard_result.precision.samples, rel=0.02)


def test_json_output_writes_nan_as_null_and_keeps_names():
    from lhlink.cli.common import json_text
    data = json.loads(json_text({"folder_NaN_1": {"mean_m": float("nan"), "n": [1, float("nan")]}}))
    assert data == {"folder_NaN_1": {"mean_m": None, "n": [1, None]}}
