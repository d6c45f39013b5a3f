"""Analysis: the README's reference figures on the shared dataset, and known truth on synthetic data."""
from __future__ import annotations

import io
import json
import re
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support import (DATASET, FIXTURES, SCENE_CONFIG, folder_of_files, present, smallest_log,
                     without_field)
from lhlink.analysis.core import alignment
from lhlink.analysis.folders import analyze_folder
from lhlink.analysis.core.metrics import accuracy, precision
from lhlink.estimate.registry import CROSSING_BEAM_REPLAY
from lhlink.estimate.series import CROSSING_BEAM, EstimateSeries, onboard
from lhlink.analysis.core.alignment import sync_events
from lhlink.cli.main import main
from lhlink.protocol import mocap, tum, usdlog
from lhlink.protocol.mocap import Mocap
from references import ACCURACY, POOLED, PRECISION, folder_of, pool

LOG_PRECISION = [k for k in PRECISION if not k.endswith(".npy")]


def test_pooling_the_per_file_references_gives_the_readme_table3():
    # arithmetic only: the pooling the folder tests rely on reproduces the README's pooled rows
    for folder, (freq, std, jitter, samples, mocap_jitter) in POOLED.items():
        logs = pool([r for k, r in PRECISION.items() if folder_of(k) == folder and "log" in k])
        mocaps = pool([r for k, r in PRECISION.items() if folder_of(k) == folder and "mocap" in k])
        assert (round(logs.freq_mean_hz, 2), round(logs.freq_std_hz, 2)) == (freq, std)
        assert (round(logs.jitter_mm, 3), logs.n) == (jitter, samples)
        assert round(mocaps.jitter_mm, 3) == mocap_jitter


@pytest.mark.dataset
@pytest.mark.parametrize("key", present(PRECISION) or ["-"])
def test_file_precision_matches_the_reference(key):
    if key == "-":
        pytest.skip("no file with a reference figure in this dataset")
    ref, path = PRECISION[key], DATASET / key
    if path.suffix == ".npy":
        track = mocap.load(path)
        got = precision([track.t_ms], [track.position])
    else:
        s = onboard(usdlog.load(path))
        got = precision([s.t_ms], [s.position])
    assert got.samples == ref.n
    assert got.freq_mean_hz == pytest.approx(ref.freq_mean_hz, abs=6e-5)
    assert got.freq_std_hz == pytest.approx(ref.freq_std_hz, abs=6e-5)
    assert got.jitter_mm == pytest.approx(ref.jitter_mm, abs=6e-5)


@pytest.mark.dataset
@pytest.mark.parametrize("folder", sorted(POOLED))
def test_table3_pools_the_files_present(folder, tmp_path):
    keys = [k for k in present(LOG_PRECISION) if folder_of(k) == folder]
    if not keys:
        pytest.skip(f"no referenced file of {folder} in this dataset")
    r = analyze_folder(folder_of_files(tmp_path, keys))
    logs = pool([PRECISION[k] for k in keys])
    mocaps = pool([PRECISION[k.replace("/log", "/mocap") + ".npy"] for k in keys])
    assert r.stationary and not r.problems
    assert r.precision.samples == logs.n
    assert r.precision.freq_mean_hz == pytest.approx(logs.freq_mean_hz, abs=1e-3)
    assert r.precision.freq_std_hz == pytest.approx(logs.freq_std_hz, abs=1e-3)
    assert r.precision.jitter_mm == pytest.approx(logs.jitter_mm, abs=1e-3)
    assert r.mocap_precision.jitter_mm == pytest.approx(mocaps.jitter_mm, abs=1e-3)


def _problem(key: str) -> alignment.AlignmentInput:
    decoded = usdlog.load(DATASET / key)
    track = mocap.load((DATASET / key).with_name(f"mocap{key[-2:]}.npy"))
    return alignment.AlignmentInput(onboard(decoded), track, *sync_events(decoded))


@pytest.mark.dataset
@pytest.mark.parametrize("key", present(ACCURACY) or ["-"])
def test_accuracy_matches_the_reference(key, tmp_path):
    if key == "-":
        pytest.skip("no file with a reference figure in this dataset")
    r = analyze_folder(folder_of_files(tmp_path, [key]))
    assert not r.stationary
    (f,) = r.files
    ref = ACCURACY[key]
    # lhlink's finer offset search may only lower the mean error the published grid reaches
    assert ref.mean_m - 0.002 <= f.accuracy.mean_m <= ref.mean_m + 0.00005
    assert abs(f.accuracy.n - ref.points) <= 0.01 * ref.points


@pytest.mark.dataset
@pytest.mark.parametrize("key", present(ACCURACY) or ["-"])
def test_published_grid_reproduces_the_reference_and_the_search_is_never_worse(key):
    if key == "-":
        pytest.skip("no file with a reference figure in this dataset")
    problem, ref = _problem(key), ACCURACY[key]
    grid_offsets, grid_err = alignment.grid_search(problem)
    assert grid_offsets == ref.offsets_ms
    assert round(grid_err, 4) == ref.mean_m
    assert len(alignment.align(problem, grid_offsets).error_m) == ref.points
    _, err = alignment.search_offsets(problem)
    assert err <= grid_err


def test_search_covers_the_whole_published_window():
    # a true offset of 98 ms: beyond the published grid's last point (95), inside its window
    problem, _, _ = synthetic_pair(latency_ms=(-98.0, -97.0))
    grid_offsets, grid_err = alignment.grid_search(problem)
    offsets, err = alignment.search_offsets(problem)
    assert grid_offsets == (95.0, 95.0) and err < grid_err
    assert offsets[0] == pytest.approx(98.0 * (1 + 2e-4), abs=0.5)
    assert offsets[1] == pytest.approx(97.0 * (1 + 2e-4), abs=0.5)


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
    return alignment.AlignmentInput(series, mocap, cf_clock(on_s), cf_clock(off_s)), rot, trans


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


def test_accuracy_statistics_of_known_errors():
    a = accuracy(np.array([0.03, 0.04, 0.0, 0.05]))
    assert (a.n, a.mean_m, a.max_m) == (4, pytest.approx(0.03), 0.05)
    assert a.rms_m == pytest.approx(np.sqrt((9 + 16 + 0 + 25) / 4) / 100)
    assert a.median_m == pytest.approx(0.035)
    assert np.isnan(accuracy(np.zeros(0)).rms_m)


def test_jitter_skips_nan_differences_and_pools_files():
    t = [np.arange(5) * 10.0, np.arange(3) * 20.0]
    p = [np.array([[0, 0, 0], [1, 0, 0], [np.nan] * 3, [1, 0, 0], [1, 1, 0]], float) / 1000,
         np.array([[0, 0, 0], [0, 0, 2], [0, 0, 2]], float) / 1000]
    result = precision(t, p)
    # differences kept: 1, 1 (file 1), 2, 0 (file 2) mm
    assert result.samples == 4
    assert result.jitter_mm == pytest.approx(np.sqrt((1 + 1 + 4 + 0) / 4))
    assert result.freq_mean_hz == pytest.approx((100 + 100 + 50 + 50) / 4)


@pytest.mark.dataset
def test_cli_handles_missing_inputs_and_writes_outputs(tmp_path, capsys):
    key = "lh2_crossingBeam_flight/log01"
    if key not in present(ACCURACY):
        pytest.skip(f"no {key} in this dataset")
    good = folder_of_files(tmp_path, [key])
    (good / "log02").symlink_to(smallest_log())  # a log without its mocap02.npy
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
    f, ref = report[good.name]["files"]["log01"], ACCURACY[key]
    assert abs(f["n"] - ref.points) <= 0.01 * ref.points and f["mean_m"] <= ref.mean_m + 5e-5
    assert set(f) >= {"n", "mean_m", "rms_m", "median_m", "p95_m", "max_m", "offsets_ms",
                      "rotation", "translation"}
    assert report[good.name]["table2"]["files"] == 2
    est = tum.load(tmp_path / "tum" / f"{good.name}_log01_estimate.tum")
    truth = tum.load(tmp_path / "tum" / f"{good.name}_log01_groundtruth.tum")
    assert len(est.t_s) == f["n"]
    assert np.linalg.norm(est.position - truth.position, axis=1).mean() == pytest.approx(f["mean_m"], abs=1e-6)
    assert (tmp_path / "plots" / "accuracy_boxplot.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.dataset
def test_log_without_sync_events_is_reported(tmp_path):
    path = smallest_log()
    log = usdlog.load(path)
    names = [et.name for et in log.event_types]
    keep = log.record_event != names.index("activeMarkerModeChanged")
    log.events["activeMarkerModeChanged"] = usdlog.loads(
        usdlog.dumps(log.slice_records(0, 0)))["activeMarkerModeChanged"]
    log.record_event = log.record_event[keep]
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "log00").write_bytes(usdlog.dumps(log))
    shutil.copy(path.with_name(f"mocap{path.name[3:]}.npy"), folder / "mocap00.npy")
    r = analyze_folder(folder)
    assert any("no activeMarkerModeChanged" in p for p in r.problems)
    assert r.files and r.files[0].alignment is None and r.precision.samples > 0


@pytest.mark.dataset
@pytest.mark.parametrize("key", [k for k in present(ACCURACY) if "crossingBeam" in k] or ["-"])
def test_replayed_crossing_beam_is_as_accurate_as_onboard(key, tmp_path):
    if key == "-":
        pytest.skip("no moving crossing-beam file with a reference figure in this dataset")
    folder = folder_of_files(tmp_path, [key])
    onboard_result = analyze_folder(folder)
    replayed = analyze_folder(folder, estimator=CROSSING_BEAM_REPLAY)
    a, b = onboard_result.files[0].accuracy, replayed.files[0].accuracy
    assert abs(a.mean_m - b.mean_m) < 1e-4 and abs(a.n - b.n) <= 0.02 * a.n
    assert replayed.precision.samples == pytest.approx(onboard_result.precision.samples, rel=0.02)


def test_flow_deck_mocap_keeps_every_marker():
    rng = np.random.default_rng(4)
    markers = rng.normal(size=(50, 4, 3))
    markers[7] = np.nan
    t = np.arange(50) * 3.333
    data = np.column_stack([t, markers.mean(axis=1), markers.reshape(50, -1)])
    track = mocap.loads(mocap.dumps(Mocap(t, markers.mean(axis=1), markers)))
    assert np.array_equal(track.markers, markers, equal_nan=True) and not track.valid[7]
    buffer = io.BytesIO()
    np.save(buffer, data)
    assert np.array_equal(mocap.loads(buffer.getvalue()).position, data[:, 1:4], equal_nan=True)
    data[3, 2] += 0.01  # a centroid that is not the markers' mean
    buffer = io.BytesIO()
    np.save(buffer, data)
    with pytest.raises(mocap.MocapFormatError, match="row 3"):
        mocap.loads(buffer.getvalue())
    buffer = io.BytesIO()
    np.save(buffer, data[:, :6])  # 4 + 2 columns: not whole markers
    with pytest.raises(mocap.MocapFormatError, match=r"\(N, 4 \+ 3k\)"):
        mocap.loads(buffer.getvalue())


@pytest.mark.dataset
@pytest.mark.parametrize("folder", sorted({p.parent.name for p in DATASET.glob("flowv2*/mocap*.npy")}
                                          if DATASET else []) or ["-"])
def test_flow_deck_folders_are_analysed_like_the_others(folder):
    if folder == "-":
        pytest.skip("no flow-deck folder in this dataset")
    r = analyze_folder(DATASET / folder)
    assert not r.problems and r.files and r.precision.samples > 0
    for f in r.files:
        assert f.series.kind == "ekf" and f.mocap.markers.shape[1:] == (4, 3)
        # the centroid column is the markers' mean wherever all four were seen
        both = f.mocap.valid & ~np.isnan(f.mocap.markers).any(axis=(1, 2))
        assert np.abs(f.mocap.markers[both].mean(axis=1) - f.mocap.position[both]).max() < 1e-9
        if f.alignment is not None:
            assert f.accuracy.n > 0.5 * len(f.series)


def test_json_output_writes_nan_as_null_and_keeps_names():
    from lhlink.cli.common import json_text
    data = json.loads(json_text({"folder_NaN_1": {"mean_m": float("nan"), "n": [1, float("nan")]}}))
    assert data == {"folder_NaN_1": {"mean_m": None, "n": [1, None]}}


def _recording(folder, logs: dict) -> None:
    """A recording folder: the given ``logNN`` bytes, each with a motion-capture file of a
    Crazyflie standing still (so nothing is to be aligned) and the mock's stations."""
    folder.mkdir(parents=True, exist_ok=True)
    still = mocap.dumps(Mocap(np.arange(900) * 3.333, np.tile([0.1, -0.2, 0.5], (900, 1))))
    for name, data in logs.items():
        (folder / name).write_bytes(data)
        (folder / f"mocap{name[3:]}.npy").write_bytes(still)
    shutil.copy(SCENE_CONFIG, folder / "system-config.yaml")


@pytest.mark.parametrize("event, name, estimator", [("lhCrossingBeam", "x", "onboard"),
                                                    ("lhAngle", "sensor", "crossing-beam")])
def test_a_log_missing_a_field_is_named_and_the_others_analysed(tmp_path, capsys, event, name,
                                                                 estimator):
    sample = (FIXTURES / "sample_log").read_bytes()
    a, b = tmp_path / "a", tmp_path / "b"
    _recording(a, {"log00": sample, "log01": without_field(sample, event, name)})
    _recording(b, {"log00": sample})
    assert main(["analyze", str(a), str(b), "--estimator", estimator]) == 1
    out, err = capsys.readouterr()
    assert err.splitlines() == [f"lhlink analyze: {a / 'log01'}: its {event} events have no "
                                f"'{name}' field"]
    table2 = out.split("Table III")[0]
    assert re.search(r"\ba +1 ", table2) and re.search(r"\bb +1 ", table2)


def test_what_the_walk_leaves_out_is_named(tmp_path, capsys):
    sample = (FIXTURES / "sample_log").read_bytes()
    root = tmp_path / "dataset"
    _recording(root / "kept", {"log00": sample})
    (root / "kept" / "mocap03.npy").write_bytes((root / "kept" / "mocap00.npy").read_bytes())
    _recording(root / "many", {"log01": sample})
    for n in (0, 2, 3):
        (root / "many" / f"mocap0{n}.npy").write_bytes((root / "many" / "mocap01.npy").read_bytes())
    (root / "mocap_only").mkdir()
    (root / "mocap_only" / "mocap00.npy").write_bytes((root / "kept" / "mocap00.npy").read_bytes())
    (root / "notes").mkdir()
    (root / ".git").mkdir()
    assert main(["analyze", str(root)]) == 0  # left out on purpose is no failure
    err = capsys.readouterr().err.splitlines()
    assert sorted(err) == sorted([
        f"lhlink analyze: left out {root / 'mocap_only'}: motion capture (1 mocapNN.npy) but no "
        "logNN to compare it with",
        f"lhlink analyze: left out {root / 'notes'}: no logNN files",
        f"lhlink analyze: left out {root / 'kept' / 'mocap03.npy'}: no log03 beside it",
        f"lhlink analyze: left out 3 motion-capture files of {root / 'many'} (mocap00.npy, "
        "mocap02.npy, mocap03.npy): no logNN of their numbers beside them"])
    for n in range(5):  # many folders for one reason share a line
        (root / f"more{n}").mkdir()
        (root / f"more{n}" / "mocap00.npy").write_bytes((root / "kept" / "mocap00.npy").read_bytes())
    assert main(["analyze", str(root)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert f"lhlink analyze: left out 6 folders of {root} (mocap_only, more0, more1, more2, " \
           "more3, more4): motion capture but no logNN to compare it with" in err
    assert len(err) == 4


def test_analyze_over_two_processes_prints_and_writes_what_one_at_a_time_does(swept_folder,
                                                                            tmp_path, capsys):
    """--jobs 2 spreads the files over two processes: the same tables, notes, JSON (quality
    scores included) and exit status as --jobs 1, a malformed log among them named in its
    place."""
    from support import run
    _two_folders(swept_folder[1], tmp_path)
    outputs = []
    for jobs in ("1", "2"):
        code, out, err = run(capsys, "analyze", tmp_path / "data", "--jobs", jobs,
                             "--json", tmp_path / f"jobs{jobs}.json")
        outputs.append((code, out, err, (tmp_path / f"jobs{jobs}.json").read_bytes()))
    assert outputs[0] == outputs[1]
    code, out, err, document = outputs[0]
    assert code == 1 and "log01" in err and out.count("/log0") == 3
    files = json.loads(document)["folders"]["a"]["files"]
    assert set(files) == {"log00", "log02"} and files["log00"] == files["log02"]
    assert "quality" in files["log00"]



def _two_folders(recorded, tmp_path):
    """``tmp_path/data``: folders a (three copies of ``recorded``'s log, the second malformed)
    and b (one copy)."""
    for name, logs in (("a", ("log00", "log01", "log02")), ("b", ("log03",))):
        folder = tmp_path / "data" / name
        folder.mkdir(parents=True)
        shutil.copy(recorded / "system-config.yaml", folder)
        for log in logs:
            shutil.copy(recorded / "log00", folder / log)
            shutil.copy(recorded / "mocap00.npy", folder / f"mocap{log[3:]}.npy")
    (tmp_path / "data" / "a" / "log01").write_bytes(b"not a log")


def test_files_spread_over_processes_from_a_process_with_threads_give_the_same(swept_folder,
                                                                             tmp_path):
    """Beside another thread (a notebook's kernel has several) the processes are not forked
    from this one but started afresh: the same results all the same."""
    import threading
    from lhlink.analysis.folders import analyze_folders, to_json
    _two_folders(swept_folder[1], tmp_path)
    folders = [tmp_path / "data" / "a", tmp_path / "data" / "b"]
    alone = to_json(analyze_folders(folders))
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        spread = to_json(analyze_folders(folders, jobs=2))
    finally:
        stop.set()
        other.join()
    assert spread == alone and set(alone["folders"]["a"]["files"]) == {"log00", "log02"}


def test_a_process_killed_while_analysing_is_one_error_not_a_hang(swept_folder, tmp_path,
                                                                  monkeypatch):
    """A forked process that dies mid-file (out of memory, a signal) loses its file: the run
    says so in one error instead of waiting for it."""
    import multiprocessing
    import os
    from lhlink.analysis import folders as analysis
    from lhlink.errors import LhlinkError
    _two_folders(swept_folder[1], tmp_path)
    parent, outcome = os.getpid(), analysis._outcome

    def dies_in_the_child(*task):
        if os.getpid() != parent:
            os._exit(3)
        return outcome(*task)
    monkeypatch.setattr(analysis, "_outcome", dies_in_the_child)
    monkeypatch.setattr(analysis, "_context", lambda: multiprocessing.get_context("fork"))
    with pytest.raises(LhlinkError, match="a process analysing the files stopped"):
        analysis.analyze_folders([tmp_path / "data" / "a", tmp_path / "data" / "b"], jobs=2)
