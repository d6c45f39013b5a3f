"""``lhlink geometry estimate`` (issue 26): cfclient's wizard through cflib's own classes against
the mock, its hand moving the Crazyflie; the stations recovered within 1 cm and 0.5 degrees of
the scene's after the solver's alignment (the packaged two-station room), the samples solved
again from their recording, and the estimate uploaded flying as accurately as the truth."""
from __future__ import annotations

import re

import numpy as np
import pytest

from support import mock_server, record, run
from lhlink.analysis.folders import analyze_folder
from lhlink.cli.room import start_from_unknown_room
from lhlink.device import geometry_estimate
from lhlink.estimate.system import geometry_errors
from lhlink.mock.motion import Sweep
from lhlink.mock.scene import load
from lhlink.protocol import system_config

WITHIN_M, WITHIN_DEG = 0.01, 0.5


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The packaged room set up from scratch once (``start_from_unknown_room``), with its mock's
    Lighthouse memory before and after."""
    tmp = tmp_path_factory.mktemp("room")
    lines = []
    with mock_server(tmp, speed=2.0) as mock:
        truth = mock.scene.system
        result = start_from_unknown_room(mock.uri, mock, truth, tmp / "system-config.yaml",
                                         say=lines.append, timeout_s=60, op_timeout_s=30)
        onboard = {sid: g for sid, g in enumerate(mock.cf.lighthouse_memory.geometries) if g.valid}
    yield truth, result, onboard, lines


def test_the_room_is_recovered_within_1_cm_and_half_a_degree(room):
    truth, result, onboard, lines = room
    assert sorted(result.errors) == truth.stations
    for sid, (distance, angle) in result.errors.items():
        assert distance < WITHIN_M and angle < WITHIN_DEG, (sid, distance, angle)
    assert lines[0].startswith("the Crazyflie forgot the geometry of stations [0, 1]")
    assert "origin: stations 0, 1 seen (" in lines[1] and lines[1].endswith("kept")
    assert sum(line.startswith("space: stations 0, 1 seen; kept") for line in lines) \
        == geometry_estimate.SPACE_SAMPLES
    assert result.estimate.residuals.rms_m < 1e-3  # the measured sweep noise, ~0.1 mm
    assert system_config.load(result.path) == result.config  # the file written is what went up
    assert onboard == result.config.geometries
    assert result.config.calibrations == truth.calibrations  # read back from the Crazyflie
    assert "mm and" in result.lines()[-2] and "of the scene's stations" in result.lines()[-1]


def test_the_command_measures_through_the_hand_and_solves_its_recording_again(tmp_path, capsys):
    out, samples = tmp_path / "system-config.yaml", tmp_path / "session.yaml"
    with mock_server(tmp_path, control=0, speed=2.0) as mock:
        code, text, err = run(capsys, "geometry", "estimate", mock.uri, "-o", out, "--space", 4,
                              "--hand", f"127.0.0.1:{mock.control.port}",
                              "--save-samples", samples, "--timeout", 60, "--op-timeout", 30)
        truth = mock.scene.system
    assert code == 0, err
    assert f"the mock's hand at 127.0.0.1:{mock.control.port} moves the Crazyflie" in text
    assert re.search(r"x axis: stations 0, 1 seen \(\d+, \d+ sweeps averaged\); kept", text)
    assert text.count("space: stations 0, 1 seen; kept") == 4
    assert re.search(r"residuals: rms \d+\.\d+ mm, max \d+\.\d+ mm over 144 angles", text)
    estimated = system_config.load(out)
    for sid, (distance, angle) in geometry_errors(estimated, truth).items():
        assert distance < WITHIN_M and angle < WITHIN_DEG, (sid, distance, angle)
    calibs = tmp_path / "calibs.yaml"
    system_config.dump(truth, calibs)
    again = tmp_path / "again.yaml"
    code, text, err = run(capsys, "geometry", "estimate", "-o", again, "--samples", samples,
                          "--calibs", calibs, "--json")
    assert code == 0, err
    assert '"samples_kept"' in text
    resolved = system_config.load(again)
    assert max(d for d, _ in geometry_errors(resolved, estimated).values()) < 1e-6


def test_without_two_stations_at_the_origin_it_says_so_and_writes_nothing(tmp_path, capsys):
    scene = load()
    scene.system = system_config.SystemConfig(scene.system.system_type,
                                              {0: scene.system.geometries[0]},
                                              {0: scene.system.calibrations[0]})
    out = tmp_path / "system-config.yaml"
    with mock_server(tmp_path, scene=scene, control=0) as mock:
        code, text, err = run(capsys, "geometry", "estimate", mock.uri, "-o", out,
                              "--hand", str(mock.control.port))
    assert code == 2 and not out.exists()
    assert "origin: stations 0 seen (50 sweeps averaged); not kept (fewer than 2 stations)" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("method", [0, 1], ids=["crossing-beam", "ekf"])
def test_the_estimate_uploaded_flies_within_10_percent_of_the_truths_accuracy(room, tmp_path,
                                                                               method):
    truth, result, _, _ = room
    scene = load()
    scene.motion = Sweep([0.0, 0.0, 1.0], [0.7, 0.6, 0.4], start_s=0.0)
    accuracy = {}
    for name, onboard in (("truth", None), ("estimate", result.config)):
        record(tmp_path / name, scene, 20.0, method=method, onboard=onboard)
        accuracy[name] = analyze_folder(tmp_path / name).accuracy.mean_m
    print(f"mean error, {method=}: " + ", ".join(f"{k} {v * 1000:.2f} mm" for k, v in accuracy.items()))
    assert accuracy["estimate"] <= 1.1 * accuracy["truth"], accuracy
    assert np.isfinite(list(accuracy.values())).all()
