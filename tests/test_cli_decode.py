"""``lhlink decode``: summary, JSON, CSV, npz, and one-line errors."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from support import FIXTURES
from lhlink.cli.main import main
from lhlink.protocol.usdlog import load

SAMPLE = FIXTURES / "sample_log"


def test_json_summary(capsys):
    assert main(["decode", str(SAMPLE), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    log = load(SAMPLE)
    assert info["version"] == 2 and info["crc_ok"] is True and info["truncated"] is False
    assert info["bytes_decoded"] == SAMPLE.stat().st_size - 4
    angle = info["events"]["lhAngle"]
    assert angle["count"] == len(log["lhAngle"])
    assert angle["fields"] == ["sensor", "basestation", "sweep", "angle", "correctedAngle"]
    assert angle["t_first_ms"] == log["lhAngle"]["timestamp"][0]


def test_csv_and_npz_exports(tmp_path, capsys):
    npz = tmp_path / "out.npz"
    assert main(["decode", str(SAMPLE), "--csv", str(tmp_path / "csv"), "--npz", str(npz)]) == 0
    log = load(SAMPLE)
    arrays = np.load(npz)
    assert np.array_equal(arrays["lhCrossingBeam/x"], log["lhCrossingBeam"]["x"])
    assert np.array_equal(arrays["fixedFrequency/timestamp"], log["fixedFrequency"]["timestamp"])
    rows = (tmp_path / "csv" / "lhAngle.csv").read_text().splitlines()
    # the time column as the published decoder names it, in its unit (ms), and the stored ticks
    assert rows[0] == "timestamp,timestamp_raw,sensor,basestation,sweep,angle,correctedAngle"
    assert len(rows) == len(log["lhAngle"]) + 1
    first = rows[1].split(",")
    assert float(first[0]) == log["lhAngle"]["timestamp"][0] == int(first[1]) / 1000  # v2: us
    assert np.float32(first[5]) == log["lhAngle"]["angle"][0]
    # existing outputs are not overwritten unasked
    assert main(["decode", str(SAMPLE), "--npz", str(npz)]) == 2
    assert "exists" in capsys.readouterr().err


def test_bad_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad"
    bad.write_bytes(b"\xbc\x07\x00\x00\x00")
    result = subprocess.run([sys.executable, "-m", "lhlink.cli.main", "decode", str(bad)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"lhlink decode: {bad}: unknown log version 7 at byte 1"]
