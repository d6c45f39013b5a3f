"""Base-station geometry refined from motion capture: a known pose error is found again."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from support import SCENE_CONFIG, dataset_logs
from lhlink.analysis.calibrate import Samples, refine
from lhlink.cli.main import main
from lhlink.estimate import registry
from lhlink.estimate.constants import N_SENSORS, SENSOR_POSITIONS_M
from lhlink.estimate.measurement import predict
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import system_config, usdlog
from lhlink.protocol.lighthouse_mem import Geometry


def _track(n: int = 400) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([0.6 * np.sin(t), 0.5 * np.sin(2 * t), 1.0 + 0.3 * np.cos(3 * t)], axis=1)


def _samples(truth_config, track, attitude=None, marker_offset=np.zeros(3)) -> Samples:
    """What a recording of ``track`` in the true room gives: ideal sweep angles (no calibration
    distortion, so they are the corrected angles) of the deck held at ``attitude`` (level if
    None), and the track of markers ``marker_offset`` from the deck's centre (body frame) in a
    motion-capture frame."""
    system = LighthouseSystem.from_config(truth_config)
    system = replace(system, calibrations=np.zeros_like(system.calibrations))
    attitude = np.broadcast_to(np.eye(3), (len(track), 3, 3)) if attitude is None else attitude
    corrected = np.zeros((len(track), N_SENSORS, 2, 2))
    for k, station in enumerate(system.stations[:2]):
        for sweep in (0, 1):
            corrected[:, :, k, sweep] = predict(track[:, None, :], SENSOR_POSITIONS_M[None], system,
                                                station, sweep, attitude[:, None], np.float64)[0]
    markers = track + attitude @ marker_offset
    mocap_r = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    mocap_t = np.array([1.0, -2.0, 0.1])
    return Samples(corrected, markers @ mocap_r.T + mocap_t,
                   Rotation.from_euler("z", 29, degrees=True).as_matrix(), mocap_t + 0.01)


def test_a_known_pose_error_of_the_second_station_is_refined_away():
    truth = system_config.load(SCENE_CONFIG)
    station = truth.stations[1]
    geo = truth.geometries[station]
    error = Rotation.from_euler("xyz", [0.4, -0.3, 0.5], degrees=True).as_matrix()
    wrong = replace(truth, geometries={**truth.geometries, station: Geometry(
        geo.origin + np.array([0.02, -0.015, 0.01]), error @ geo.rotation, True)})
    result = refine(_samples(truth, _track()), wrong)
    found = result.config.geometries[station]
    assert np.linalg.norm(found.origin - geo.origin) < 0.001
    turn = Rotation.from_matrix(found.rotation.astype(np.float64) @ geo.rotation.T.astype(np.float64))
    assert np.degrees(turn.magnitude()) < 0.05
    assert result.rms_after_mm < 0.1 < 5 < result.rms_before_mm
    assert result.marker_offset_mm is None  # a level deck: the offset is the alignment's


def test_the_markers_offset_from_a_tilted_deck_is_found_with_the_pose():
    """Held by hand, the deck rolls and pitches up to 40 degrees and yaws around; the markers sit
    3 cm above its centre and 1 cm aside. The fit finds the offset within 1 mm and the
    station's pose as well as on a level deck."""
    truth = system_config.load(SCENE_CONFIG)
    station = truth.stations[1]
    geo = truth.geometries[station]
    wrong = replace(truth, geometries={**truth.geometries, station: Geometry(
        geo.origin + np.array([-0.01, 0.02, 0.0]), geo.rotation, True)})
    t = np.linspace(0, 2 * np.pi, 400)
    attitude = Rotation.from_euler("xyz", np.stack([40 * np.sin(3 * t), 30 * np.cos(2 * t),
                                                    90 * np.sin(t)], axis=1), degrees=True).as_matrix()
    offset = np.array([0.01, 0.0, 0.03])
    result = refine(_samples(truth, _track(), attitude, offset), wrong)
    assert np.linalg.norm(np.array(result.marker_offset_mm) - offset * 1000) < 1.0
    assert np.linalg.norm(result.config.geometries[station].origin - geo.origin) < 0.001
    assert result.rms_after_mm < 0.1


def test_calibrate_refuses_to_overwrite_and_needs_moving_recordings(tmp_path, capsys):
    out = tmp_path / "refined.yaml"
    out.write_text("mine")
    assert main(["calibrate", str(tmp_path), "--config", str(SCENE_CONFIG), "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "mine"
    assert main(["calibrate", str(tmp_path), "--config", str(SCENE_CONFIG), "-o",
                 str(tmp_path / "new.yaml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "moving recordings" in err


@pytest.mark.dataset
@pytest.mark.parametrize("flights, estimator", [("lh2_crossingBeam_flight", "crossing-beam"),
                                                ("lh2_kalman_flight", "ekf"),
                                                ("lh2_crossingBeam_flight", "frames-compensated"),
                                                ("lh1_crossingBeam_flight", "crossing-beam")])
def test_geometry_fitted_on_hand_held_files_improves_flights_it_was_not_fitted_on(flights, estimator):
    """The issue's target: the crossing-beam replay of flights with the geometry refined on
    the hand-held recordings is at least 40 % more accurate than with the recorded one. The
    same holds for the EKF flights replayed through the offline EKF (same room, same config):
    a refined geometry uploaded to the Crazyflie serves its onboard EKF too."""
    from lhlink.analysis.calibrate import refine_folders
    from lhlink.analysis.folders import analyze_file
    estimator = registry.estimator(estimator)
    system_name = flights[:3]
    hand_held = sorted({p.parent for p in dataset_logs(f"{system_name}_crossingBeam_move")})
    paths = dataset_logs(flights)
    if not hand_held or not paths:
        pytest.skip(f"needs {system_name}_crossingBeam_move (hand-held) and {flights}")
    recorded = system_config.load(hand_held[0] / "system-config.yaml")
    refined = refine_folders(hand_held, recorded).config
    same_room = [p for p in paths if system_config.load(p.parent / "system-config.yaml") == recorded
                 and (estimator.pulse_processor is None or "lhUartFrame" in usdlog.load(p))]
    if not same_room:
        pytest.skip(f"{flights} holds no recording of the hand-held files' geometry "
                    "(with frames, for a frame replay)")
    for path in same_room:
        before = analyze_file(path, estimator, LighthouseSystem.from_config(recorded))
        after = analyze_file(path, estimator, LighthouseSystem.from_config(refined))
        assert after.accuracy.mean_m <= 0.6 * before.accuracy.mean_m, path
