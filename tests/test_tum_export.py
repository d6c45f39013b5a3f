"""``lhlink analyze --export-tum``: the files as evo reads them, lhlink's accuracy from the aligned
ones, and the attitude where the estimator has one, against simulated truth and the dataset."""
from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support import folder_of_files, present, record
from lhlink.cli.main import main
from lhlink.mock.scene import DEFAULT_SCENE, load, standing
from references import ACCURACY

IDENTITY_WXYZ = [1.0, 0.0, 0.0, 0.0]


def read_as_evo(path):
    """As evo's ``file_interface.read_tum_trajectory_file``: lines that start with ``#`` skipped,
    each split on single spaces into 8 entries; returns times, positions, quaternions w first."""
    with open(path) as f:
        rows = list(csv.reader((line for line in f if not line.startswith("#")), delimiter=" "))
    assert rows and len(rows[0]) == 8 and all(len(r) == 8 for r in rows), path
    mat = np.array(rows).astype(float)
    return mat[:, 0], mat[:, 1:4], np.roll(mat[:, 4:], 1, axis=1)


def header(path) -> list[str]:
    with open(path) as f:
        return [line[2:].strip() for line in f if line.startswith("#")]


def _export(folder, out, *extra):
    code = main(["analyze", str(folder), "--export-tum", str(out / "tum"), "--json",
                 str(out / "r.json"), *extra])
    return code, json.loads((out / "r.json").read_text())["folders"][folder.name]["files"]


def _check_aligned_pair(out, stem, figures):
    t, est, q = read_as_evo(out / "tum" / f"{stem}_estimate.tum")
    t_gt, truth, q_gt = read_as_evo(out / "tum" / f"{stem}_groundtruth.tum")
    assert np.array_equal(t, t_gt) and len(t) == figures["n"]
    err = np.linalg.norm(est - truth, axis=1)
    assert err.mean() == pytest.approx(figures["mean_m"], abs=1e-6)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(figures["rms_m"], abs=1e-6)
    assert err.max() == pytest.approx(figures["max_m"], abs=1e-6)
    assert np.allclose(q_gt, IDENTITY_WXYZ)  # the mocap's centroid has no attitude
    assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-6)
    return t, est, q


def test_export_of_a_simulated_sweep_reads_as_evo_and_gives_lhlinks_accuracy(swept_folder, tmp_path):
    scene, folder = swept_folder
    code, files = _export(folder, tmp_path)
    assert code == 0
    stem = f"{folder.name}_log00"
    assert sorted(p.name for p in (tmp_path / "tum").iterdir()) == sorted(
        f"{stem}_{kind}.tum" for kind in ("estimate", "groundtruth", "estimate_raw",
                                          "groundtruth_raw", "estimate_raw_mocap_clock"))
    _, _, q = _check_aligned_pair(tmp_path, stem, files["log00"])
    # the deck was level and faced x of the Lighthouse frame: its yaw from the four sensors is
    # 0 there, and in the mocap frame the turn between the frames (the scene's 30 degrees)
    t_raw, _, q_raw = read_as_evo(tmp_path / "tum" / f"{stem}_estimate_raw.tum")
    yaw_raw = Rotation.from_quat(np.roll(q_raw, -1, axis=1)).as_euler("ZYX", degrees=True)
    assert np.abs(np.median(yaw_raw, axis=0)).max() < 0.5 and np.abs(yaw_raw[:, 1:]).max() == 0
    turn = Rotation.from_quat(np.roll(q, -1, axis=1)) * Rotation.from_matrix(scene.mocap.rotation).inv()
    assert np.median(np.degrees(turn.magnitude())) < 0.5
    # raw: the Crazyflie's clock and the motion capture's, each as recorded
    assert np.all(np.diff(t_raw) >= 0) and len(t_raw) > files["log00"]["n"]
    t_mc, p_mc, _ = read_as_evo(tmp_path / "tum" / f"{stem}_groundtruth_raw.tum")
    assert np.isfinite(p_mc).all() and len(t_mc) > 250 * 8 * 0.9  # 300 Hz, the dropouts left out
    for kind in ("estimate", "estimate_raw", "groundtruth", "groundtruth_raw",
                 "estimate_raw_mocap_clock"):
        lines = header(tmp_path / "tum" / f"{stem}_{kind}.tum")
        assert any(line.startswith("clock:") for line in lines)
        assert any(line.startswith("attitude:") for line in lines)
    # an existing export is not overwritten unasked
    assert main(["analyze", str(folder), "--export-tum", str(tmp_path / "tum")]) == 2


def test_evo_itself_reads_the_export_and_reports_lhlinks_figures(swept_folder, tmp_path):
    file_interface = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics, sync
    _, folder = swept_folder
    _, files = _export(folder, tmp_path)
    stem = f"{folder.name}_log00"
    figures = files["log00"]
    for est_kind, align in (("estimate", False), ("estimate_raw_mocap_clock", True)):
        ref = file_interface.read_tum_trajectory_file(str(tmp_path / "tum" / f"{stem}_groundtruth.tum"))
        est = file_interface.read_tum_trajectory_file(str(tmp_path / "tum" / f"{stem}_{est_kind}.tum"))
        ref, est = sync.associate_trajectories(ref, est)
        if align:  # evo_ape --align: evo finds the frame transform itself
            est.align(ref)
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((ref, est))
        stats = ape.get_all_statistics()
        for evo_name, ours in (("mean", "mean_m"), ("rmse", "rms_m"), ("median", "median_m"),
                               ("max", "max_m")):
            assert stats[evo_name] == pytest.approx(figures[ours], abs=1e-6)


def associate_as_evo(t_ref, t_est, max_diff=0.01):
    """evo's ``sync.associate_trajectories`` (nearest_time): the trajectory with fewer poses
    leads, each of its stamps takes the other's nearest within ``max_diff`` (a tie: the
    earlier); returns the matched indices (reference, estimate)."""
    est_longer = len(t_est) > len(t_ref)
    short, long = (t_ref, t_est) if est_longer else (t_est, t_ref)
    mine, theirs = [], []
    for k, stamp in enumerate(short):
        if stamp < long[0] - max_diff or stamp > long[-1] + max_diff:
            continue
        j = min(int(np.searchsorted(long, stamp, side="right")), len(long) - 1)
        above, below = long[j] - stamp, (stamp - long[j - 1] if j > 0 else np.inf)
        if above <= max_diff and above < below:
            best = j
        elif below <= max_diff and below <= above:
            best = j - 1
        else:
            continue
        mine.append(k)
        theirs.append(best)
    return (np.array(mine), np.array(theirs)) if est_longer else (np.array(theirs), np.array(mine))


def interpolated_as_evo(t_ref, p_ref, t_est):
    """evo's ``--sync_method interpolation``: the denser trajectory (here the reference)
    resampled at the other's stamps, positions linearly (clamped at the ends)."""
    i = np.clip(np.searchsorted(t_ref, t_est, side="left"), 1, len(t_ref) - 1)
    dt = t_ref[i] - t_ref[i - 1]
    frac = np.clip(np.where(dt > 0, (t_est - t_ref[i - 1]) / np.where(dt > 0, dt, 1), 0), 0, 1)
    return p_ref[i - 1] + frac[:, None] * (p_ref[i] - p_ref[i - 1])


def umeyama_as_evo(x, y):
    """evo's ``geometry.umeyama_alignment`` without scale (``evo_ape --align``): the rotation
    and translation taking the points ``x`` (n, 3) onto ``y``."""
    mx, my = x.mean(axis=0), y.mean(axis=0)
    u, _, v = np.linalg.svd((y - my).T @ (x - mx) / len(x))
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(v) < 0:
        s[2, 2] = -1
    r = u @ s @ v
    return r, my - r @ mx


def ape_as_evo(ref_path, est_path, sync="nearest_time"):
    """``evo_ape tum REF EST --align``: the translation errors (m) and the rotation angles (deg)
    of the associated, aligned poses."""
    t_ref, p_ref, q_ref = read_as_evo(ref_path)
    t_est, p_est, q_est = read_as_evo(est_path)
    if sync == "interpolation":
        p_ref, q_ref = interpolated_as_evo(t_ref, p_ref, t_est), np.tile(IDENTITY_WXYZ, (len(t_est), 1))
    else:
        i, j = associate_as_evo(t_ref, t_est)
        p_ref, q_ref, p_est, q_est = p_ref[i], q_ref[i], p_est[j], q_est[j]
    r, t = umeyama_as_evo(p_est, p_ref)
    err = np.linalg.norm(p_est @ r.T + t - p_ref, axis=1)
    turned = Rotation.from_matrix(r) * Rotation.from_quat(np.roll(q_est, -1, axis=1))
    angle = np.degrees((Rotation.from_quat(np.roll(q_ref, -1, axis=1)).inv() * turned).magnitude())
    return err, angle


def test_evo_aligns_the_raw_track_on_the_mocap_clock_itself_and_gets_lhlinks_error(swept_folder,
                                                                                  tmp_path):
    """The replayed EKF's estimates as given (Lighthouse frame, its attitude), on the motion
    capture's clock: read, associated and aligned as evo does, they give lhlink's mean error,
    with the motion capture interpolated at their times, or as recorded with evo's
    interpolation; its nearest-frame association is within half a frame of it. The attitude is
    the filter's, so evo's rotation error means something."""
    _, folder = swept_folder
    code, files = _export(folder, tmp_path, "--estimator", "ekf")
    assert code == 0
    figures, tum = files["log00"], tmp_path / "tum"
    stem = f"{folder.name}_log00"
    est = tum / f"{stem}_estimate_raw_mocap_clock.tum"
    t, p, q = read_as_evo(est)
    assert len(t) == figures["n"] and not np.allclose(q, IDENTITY_WXYZ, atol=1e-3)
    # as estimated: the Lighthouse frame, the times those of lhlink's aligned pair
    t_raw, p_raw, _ = read_as_evo(tum / f"{stem}_estimate_raw.tum")
    assert np.isin(p, p_raw).all(axis=1).all()
    assert np.array_equal(t, read_as_evo(tum / f"{stem}_groundtruth.tum")[0])
    err, angle = ape_as_evo(tum / f"{stem}_groundtruth.tum", est)
    assert err.mean() == pytest.approx(figures["mean_m"], rel=1e-4)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(figures["rms_m"], rel=1e-4)
    assert angle.mean() > 1.0  # the mocap's centroid has no attitude: the filter's is all of it
    err, _ = ape_as_evo(tum / f"{stem}_groundtruth_raw.tum", est, sync="interpolation")
    assert err.mean() == pytest.approx(figures["mean_m"], rel=0.01)
    err, _ = ape_as_evo(tum / f"{stem}_groundtruth_raw.tum", est)
    assert len(err) == figures["n"] and err.mean() == pytest.approx(figures["mean_m"], rel=0.1)


@pytest.mark.parametrize("method", ["crossing-beam", "ekf"])
def test_a_standing_crazyflie_is_exported_with_its_yaw(method, tmp_path):
    scene = load(DEFAULT_SCENE)
    scene = standing(scene.system, [0.3, -0.2, 0.0], yaw_deg=40.0)
    if method == "crossing-beam":
        config = None  # the packaged config: onboard crossing-beam estimates and the angles
    else:  # the onboard EKF, its attitude logged as current firmware names it
        config = ("1\n4096\nlog\n0\non:fixedFrequency\n100\n1\nstateEstimate.x\nstateEstimate.y\n"
                  "stateEstimate.z\nstateEstimate.qx\nstateEstimate.qy\nstateEstimate.qz\n"
                  "stateEstimate.qw\non:activeMarkerModeChanged\non:lhAngle\n")
    folder = tmp_path / "standing"
    record(folder, scene, 3.0, method=0 if method == "crossing-beam" else 1, config=config)
    code, files = _export(folder, tmp_path)
    assert code == 0 and files == {}  # standing still: not aligned, the raw tracks written
    path = tmp_path / "tum" / "standing_log00_estimate_raw.tum"
    _, _, q = read_as_evo(path)
    yaw = Rotation.from_quat(np.roll(q, -1, axis=1)).as_euler("ZYX", degrees=True)[:, 0]
    assert np.median(yaw) == pytest.approx(40.0, abs=0.5)
    source = next(line for line in header(path) if line.startswith("attitude:"))
    assert ("four sensor" in source) if method == "crossing-beam" else ("stateEstimate.qx" in source)
    assert not (tmp_path / "tum" / "standing_log00_estimate.tum").exists()
    if method == "crossing-beam":  # the log has the IMU and the angles: the EKF replays from it
        again = tmp_path / "again"
        again.mkdir()
        _export(folder, again, "--estimator", "ekf")
        _, _, q = read_as_evo(again / "tum" / "standing_log00_estimate_raw.tum")
        yaw = Rotation.from_quat(np.roll(q, -1, axis=1)).as_euler("ZYX", degrees=True)[:, 0]
        # the filter's yaw, from its four-sensor yaw updates, a little short of the truth
        assert np.median(yaw) == pytest.approx(40.0, abs=2.5)


@pytest.mark.dataset
def test_replayed_ekf_export_carries_the_filters_attitude_into_the_mocap_frame(tmp_path):
    key = "lh2_kalman_flight/log01"
    if key not in present(ACCURACY):
        pytest.skip(f"no {key} in this dataset")
    folder = folder_of_files(tmp_path, [key])
    code, files = _export(folder, tmp_path, "--estimator", "ekf")
    assert code == 0
    stem = f"{folder.name}_log01"
    t, _, q = _check_aligned_pair(tmp_path, stem, files["log01"])
    assert not np.allclose(q, IDENTITY_WXYZ, atol=1e-3)
    # each aligned point is a raw estimate, at the time the raw file's header maps it to, its
    # attitude turned by the fitted rotation
    t_raw, _, q_raw = read_as_evo(tmp_path / "tum" / f"{stem}_estimate_raw.tum")
    line = next(h for h in header(tmp_path / "tum" / f"{stem}_estimate_raw.tum") if "puts" in h)
    a, b = (float(v) for v in re.search(r"at ([-\d.]+) \+ ([\d.]+) t", line).groups())
    at = (t - a) / b  # the aligned times (the motion capture's clock) on the Crazyflie's
    i = np.clip(np.searchsorted(t_raw, at), 1, len(t_raw) - 1)
    i = np.where(np.abs(t_raw[i - 1] - at) < np.abs(t_raw[i] - at), i - 1, i)
    assert np.abs(t_raw[i] - at).max() < 1e-5
    turned = Rotation.from_matrix(np.array(files["log01"]["rotation"])) * \
        Rotation.from_quat(np.roll(q_raw[i], -1, axis=1))
    aligned = Rotation.from_quat(np.roll(q, -1, axis=1))
    assert np.degrees((turned.inv() * aligned).magnitude()).max() < 1e-4


@pytest.mark.dataset
def test_onboard_ekf_logs_of_the_dataset_have_no_attitude_and_say_so(tmp_path):
    key = "lh2_kalman_flight/log01"
    if key not in present(ACCURACY):
        pytest.skip(f"no {key} in this dataset")
    folder = folder_of_files(tmp_path, [key])
    _export(folder, tmp_path)
    path = tmp_path / "tum" / f"{folder.name}_log01_estimate.tum"
    _, _, q = read_as_evo(path)
    assert np.allclose(q, IDENTITY_WXYZ)
    assert any(line.startswith("attitude: identity: the log holds no attitude")
               for line in header(path))
