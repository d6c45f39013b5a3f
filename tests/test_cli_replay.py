"""``lhlink replay``: the JSON report, estimate exports, and clear refusals."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from support import DATASET, FIXTURES, kinds_of_angles_log, make_config, present
from lhlink.cli.main import main
from lhlink.estimate.constants import LH1
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import system_config
from references import PRECISION

KEY = "lh2_crossingBeam_jitter/log00"


@pytest.mark.dataset
def test_json_report_and_exports(tmp_path, capsys):
    if KEY not in present(PRECISION):
        pytest.skip(f"no {KEY} in this dataset")
    log, config = DATASET / KEY, (DATASET / KEY).with_name("system-config.yaml")
    estimates = PRECISION[KEY].n + 1  # the reference counts the differences between them
    out = tmp_path / "est.npz"
    assert main(["replay", str(log), "--config", str(config), "--json", "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"firmware", "corrected_angle", "crossing_beam"}
    assert report["firmware"] == "2021"  # the header's triggers are the dataset build's
    assert set(report["corrected_angle"]) == {"n", "max_abs_err_rad", "frac_within_1e-6", "pairs",
                                              "lone", "not_comparable"}
    assert report["corrected_angle"]["pairs"]["reproduced"] == report["corrected_angle"]["n"]
    beam = report["crossing_beam"]
    assert beam["onboard_count"] == estimates and beam["replayed_count"] == estimates
    assert {"n", "max_err_m", "median_err_m", "frac_within_1e-5"} <= set(beam["oracle"])
    assert beam["oracle"]["max_err_m"] < 1e-5
    arrays = np.load(out)
    assert len(arrays["t_ms"]) == estimates and set(arrays) == {"t_ms", "x", "y", "z", "delta"}
    csv = tmp_path / "est.csv"
    assert main(["replay", str(log), "--config", str(config), "--out", str(csv)]) == 0
    rows = csv.read_text().splitlines()
    assert rows[0] == "t_ms,x,y,z,delta" and len(rows) == estimates + 1
    assert np.isclose(float(rows[1].split(",")[1]), arrays["x"][0])


@pytest.mark.dataset
def test_wrong_system_type_is_one_line(capsys):
    code = main(["replay", str(DATASET / "lh2_crossingBeam_flight" / "log01"), "--config",
                 str(DATASET / "lh1_crossingBeam_flight" / "system-config.yaml")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "lhlink replay: the config is for LH1 but the log was recorded with LH2 base stations (")


def test_bad_config_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("type: lighthouse_system_configuration\nversion: '1'\nsystemType: 7\n")
    assert main(["replay", str(FIXTURES / "sample_log"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "systemType" in err[0] and str(bad) in err[0]


def test_out_suffix_is_checked(tmp_path, capsys):
    assert main(["replay", str(FIXTURES / "sample_log"), "--config", "x.yaml",
                 "--out", str(tmp_path / "est.txt")]) == 2
    assert "suffix must be .npz or .csv" in capsys.readouterr().err


def test_the_summary_says_what_was_not_reproduced_and_why(tmp_path, capsys):
    config = make_config(LH1)
    (tmp_path / "system-config.yaml").write_text(system_config.dumps(config))
    (tmp_path / "log00").write_bytes(kinds_of_angles_log(LighthouseSystem.from_config(config)))
    assert main(["replay", str(tmp_path / "log00"), "--config",
                 str(tmp_path / "system-config.yaml")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"8 events, 37\.5000% within 1e-6 rad of the logged value, max error "
                     r"\d\.\d\de-\d\d rad\n", out)  # the maximum leaves out what has no value
    assert "    in pairs        6: 2 reproduced, 2 corrected onboard from an older sweep 0 than the " \
           "one written (not reproducible), 2 differ\n" in out
    assert "    lone sweeps     2: 1 reproduced (" in out
    assert "    not comparable  1: no replayed value (a lone sweep before any pair of its slot)" in out
