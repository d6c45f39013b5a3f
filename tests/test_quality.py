"""The crossing-beam quality score: a displaced ray raises it, and on real hand-held
recordings it predicts the large aligned errors that delta does not."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from support import SCENE_CONFIG, dataset_logs
from lhlink.analysis.core import quality as quality_core
from lhlink.cli.main import main
from lhlink.estimate import crossing_beam, quality
from lhlink.estimate.constants import N_SENSORS, SENSOR_POSITIONS_M
from lhlink.estimate.measurement import predict
from lhlink.estimate.motion import motion_shift
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import system_config


def _ideal_angles(system: LighthouseSystem, position) -> np.ndarray:
    """Angles ``(1, sensor, 2 stations, 2 sweeps)`` of a level deck at ``position``, without
    calibration distortion (so they are the corrected angles too)."""
    out = np.zeros((1, N_SENSORS, 2, 2))
    for k, station in enumerate(system.stations[:2]):
        for sweep in (0, 1):
            out[0, :, k, sweep] = predict(np.asarray(position, float), SENSOR_POSITIONS_M, system,
                                          station, sweep, dtype=np.float64)[0]
    return out


def test_one_displaced_ray_raises_the_score_and_barely_moves_delta():
    system = LighthouseSystem.from_config(system_config.load(SCENE_CONFIG))
    system = replace(system, calibrations=np.zeros_like(system.calibrations))
    clean = _ideal_angles(system, [0.2, 0.1, 1.0])
    displaced = clean.copy()
    displaced[0, 2, 0, 0] += 0.003  # sensor 2, station 0, first sweep: within its light plane
    pair = tuple(system.stations[:2])
    a = quality.features(clean, system, pair, np.array([0.0]))
    b = quality.features(displaced, system, pair, np.array([0.0]))
    assert quality.score(a)[0] < 0.01 < 1.0 < quality.score(b)[0]


def test_the_motion_term_is_how_far_a_moving_decks_sweeps_moved_its_estimate():
    """A deck moving at 2 m/s, its four sweeps taken 15, 8, 7 and 0 ms before each estimate
    (two stations' LH2 pattern): the crossing beam lands off the deck's position at the
    sweeps' mean time, by the motion term (within 10 %); a deck at rest has none."""
    system = LighthouseSystem.from_config(system_config.load(SCENE_CONFIG))
    system = replace(system, calibrations=np.zeros_like(system.calibrations))
    pair = tuple(system.stations[:2])
    sweep_s = np.array([[-0.015, -0.008], [-0.007, 0.0]])
    t_s = np.arange(20) * 0.02
    velocity = np.array([1.6, -1.2, 0.0])
    at = lambda t: np.array([0.2, 0.1, 1.0]) + velocity * t  # noqa: E731
    angles = np.zeros((len(t_s), N_SENSORS, 2, 2))
    for n, t in enumerate(t_s):
        for k, station in enumerate(pair):
            for sweep in (0, 1):
                angles[n, :, k, sweep] = predict(at(t + sweep_s[k, sweep]), SENSOR_POSITIONS_M,
                                                 system, station, sweep, dtype=np.float64)[0]
    times = np.broadcast_to(sweep_s, (len(t_s), 2, 2))
    f = quality.features(angles, system, pair, t_s * 1000, times)
    position, _, _ = crossing_beam.estimate(angles, system, pair, np.float64)
    truth = np.array([at(t + sweep_s.mean()) for t in t_s])  # where the deck was, mean sweep time
    off = np.linalg.norm(position - truth, axis=1) * 1000
    assert off.min() > 3  # the motion matters: millimetres
    assert np.allclose(f.motion_mm, off, rtol=0.1)
    shift = motion_shift(position, t_s, times, system, pair)  # what the compensation takes back
    assert np.all(np.linalg.norm(position - shift - truth, axis=1) * 1000 < 0.1 * off)
    still = quality.features(np.broadcast_to(angles[:1], angles.shape), system, pair, t_s * 1000, times)
    assert np.all(still.motion_mm < 1e-6)


def test_auc_and_rejection_on_known_labels():
    large = np.array([False, False, False, True, False, True])
    assert quality_core.auc(np.array([1, 2, 3, 10, 4, 9.0]), large) == 1.0
    assert quality_core.auc(np.array([10, 9, 8, 1, 7, 2.0]), large) == 0.0
    assert quality_core.auc(np.ones(3), np.zeros(3, bool)) is None
    # ties share their mean rank (half of each tie across the classes counts)
    assert quality_core.auc(np.array([1, 1, 1, 1.0]), np.array([True, False, True, False])) == 0.5
    assert quality_core.average_ranks(np.array([3, 1, 3, 2.0])).tolist() == [3.5, 1.0, 3.5, 2.0]
    assert np.isnan(quality_core.average_ranks(np.array([1, np.nan]))).all()


def test_a_quality_gate_must_be_positive(capsys):
    assert main(["analyze", ".", "--quality-gate", "0"]) == 2
    assert "--quality-gate 0" in capsys.readouterr().err


@pytest.mark.dataset
def test_on_hand_held_lh2_files_the_score_predicts_large_errors_better_than_delta(tmp_path):
    """Labels are the aligned errors over 5 cm (the paper's alignment, as lhlink analyze runs
    it); the score has no parameter fitted to these files."""
    folders = sorted({p.parent for p in dataset_logs("lh2_crossingBeam_move")})
    if not folders:
        pytest.skip("no hand-held LH2 crossing-beam folder in the dataset here")
    out = tmp_path / "a.json"
    assert main(["analyze", *map(str, folders), "--json", str(out)]) == 0
    files = [f for folder in json.loads(out.read_text())["folders"].values()
             for f in folder["files"].values() if f["quality"]["auc_score"] is not None]
    # a file with a few such errors says little on its own (one error missed moves its AUC and
    # cut by a lot): those with five or more are judged each, all of them pooled
    judged = [f for f in files if f["quality"]["share_over_5cm"]["all"] * f["n"] >= 5]
    if not judged:
        pytest.skip("no hand-held LH2 file here with five or more errors over 5 cm")
    for f in judged:
        q = f["quality"]
        assert q["auc_score"] >= 0.75 and q["auc_score"] > q["auc_delta"], f
    n = np.array([f["n"] for f in files], float)
    share = [f["quality"]["share_over_5cm"] for f in files]
    large_all = sum(s["all"] * k for s, k in zip(share, n)) / n.sum()
    large_kept = sum(s["reject10_score"] * k for s, k in zip(share, n)) / n.sum()  # ~0.9 n kept each
    assert large_kept <= 0.75 * large_all  # the target: the worst tenth cuts them by 25 %
