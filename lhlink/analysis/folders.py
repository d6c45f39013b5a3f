"""Analyse dataset folders (``logNN`` + ``mocapNN.npy`` + ``system-config.yaml``) into the paper's tables.

Problems with one file (a missing mocap file, no LED sync events, a bad log)
are collected as one-line messages and the other files are still analysed.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import system_config, usdlog
from lhlink.protocol.errors import FormatError

from ..errors import LhlinkError
from ..estimate import crossing_beam_replay
from ..estimate.ekf_replay import replay_ekf
from ..estimate.system import LighthouseSystem
from ..estimate import series as series_mod
from .core.alignment import Alignment, Problem, align, search_offsets
from .core.metrics import Accuracy, Precision, accuracy, is_stationary, precision

LOG_NAME = re.compile(r"^log(\d\d)$")
ESTIMATORS = ("onboard", "replay-cb", "replay-ekf")


@dataclass
class FileResult:
    """One log: its estimates, mocap, and (for a moving track) alignment and accuracy."""

    name: str
    series: series_mod.EstimateSeries
    mocap: mocap_format.Mocap | None
    alignment: Alignment | None
    accuracy: Accuracy | None
    duration_s: float


@dataclass
class FolderResult:
    name: str
    path: Path
    files: list[FileResult] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    stationary: bool = False
    precision: Precision | None = None
    mocap_precision: Precision | None = None
    accuracy: Accuracy | None = None

    @property
    def duration_s(self) -> float:
        return float(sum(f.duration_s for f in self.files))


def find_logs(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if LOG_NAME.match(p.name))


def scenario_folders(path: Path) -> list[Path]:
    """The recording folders at ``path``: itself if it holds ``logNN`` files, else each of its
    sub-folders that does, looked for in ``data/`` first (the public dataset's repository
    keeps its scenario folders there, and ``config.txt`` beside ``data/``)."""
    path = Path(path)
    if not path.is_dir() or find_logs(path):
        return [path]
    base = path / "data" if (path / "data").is_dir() else path
    found = sorted(p for p in base.iterdir() if p.is_dir() and find_logs(p))
    return found or [path]


def estimates_for(log: usdlog.UsdLog, estimator: str, system: LighthouseSystem | None):
    if estimator == "onboard":
        return series_mod.onboard(log)
    if system is None:
        raise series_mod.AnalysisInputError(f"{estimator} needs the folder's system-config.yaml")
    if estimator == "replay-cb":
        e = crossing_beam_replay.replay(log, system).estimates
        return series_mod.from_crossing_beam(log, e.t_ms, e.position, e.delta)
    if estimator == "replay-ekf":
        crossing_beam_replay.check_system_type(log, system)
        e = replay_ekf(log, system)
        return series_mod.EstimateSeries(series_mod.EKF, e.t_ms, e.position, None,
                                         log["lhAngle"].timestamp_ms)
    raise ValueError(f"unknown estimator {estimator!r}")


def analyze_file(path: Path, estimator: str, system: LighthouseSystem | None,
                 problems: list[str]) -> FileResult | None:
    try:
        log = usdlog.load(path)
        series = estimates_for(log, estimator, system)
    except (FormatError, LhlinkError) as e:
        problems.append(f"{path}: {e}")
        return None
    mocap_path = path.with_name(f"mocap{path.name[3:]}.npy")
    mocap = alignment = acc = None
    try:
        start, end = series_mod.sync_events(log)
        duration_s = (end - start) / 1000
    except LhlinkError as e:
        problems.append(f"{path}: {e}; not aligned")
        duration_s = (series.t_ms[-1] - series.t_ms[0]) / 1000 if len(series) > 1 else 0.0
        start = None
    if mocap_path.exists():
        try:
            mocap = mocap_format.load(mocap_path)
        except FormatError as e:
            problems.append(str(e))
    else:
        problems.append(f"{mocap_path}: missing; {path.name} is not aligned")
    if mocap is not None:
        duration_s = (mocap.t_ms[-1] - mocap.t_ms[0]) / 1000
        # a stationary track pins no rotation down: its "accuracy" would measure only noise
        if start is not None and not is_stationary(mocap.position):
            problem = Problem(series, mocap, start, end)
            offsets, _ = search_offsets(problem)
            alignment = align(problem, offsets)
            acc = accuracy(alignment.error_m)
    return FileResult(path.name, series, mocap, alignment, acc, duration_s)


def analyze_folder(folder: Path, estimator: str = "onboard") -> FolderResult:
    folder = Path(folder)
    result = FolderResult(folder.name, folder)
    if not folder.is_dir():
        result.problems.append(f"{folder}: not a folder")
        return result
    system = None
    config_path = folder / "system-config.yaml"
    if estimator != "onboard" and config_path.exists():
        try:
            system = LighthouseSystem.from_config(system_config.load(config_path))
        except FormatError as e:
            result.problems.append(str(e))
    logs = find_logs(folder)
    if not logs:
        result.problems.append(f"{folder}: no logNN files")
        return result
    for path in logs:
        file_result = analyze_file(path, estimator, system, result.problems)
        if file_result is not None:
            result.files.append(file_result)
    if not result.files:
        return result
    mocaps = [f.mocap for f in result.files if f.mocap is not None]
    result.stationary = bool(mocaps) and all(is_stationary(m.position) for m in mocaps)
    result.precision = precision([f.series.t_ms for f in result.files],
                                 [f.series.position for f in result.files])
    if mocaps:
        result.mocap_precision = precision([m.t_ms for m in mocaps], [m.position for m in mocaps])
    errors = [f.alignment.error_m for f in result.files if f.alignment is not None]
    if errors:
        result.accuracy = accuracy(np.concatenate(errors))
    return result


def to_json(results: list[FolderResult]) -> dict:
    """The ``--json`` document: per folder its tables, and per file its accuracy and transform."""
    folders = {}
    for r in results:
        table3 = None
        if r.precision is not None:
            table3 = {"freq_mean_hz": r.precision.freq_mean_hz, "freq_std_hz": r.precision.freq_std_hz,
                      "jitter_mm": r.precision.jitter_mm, "samples": r.precision.samples,
                      "mocap_jitter_mm": r.mocap_precision.jitter_mm if r.mocap_precision else None}
        files = {}
        for f in r.files:
            if f.alignment is None:
                continue
            files[f.name] = {**f.accuracy.as_dict(), "offsets_ms": list(f.alignment.offsets_ms),
                             "rotation": f.alignment.rotation.tolist(),
                             "translation": f.alignment.translation.tolist()}
        folders[r.name] = {"stationary": r.stationary,
                           "table2": {"files": len(r.files), "duration_s": r.duration_s},
                           "table3": table3,
                           "accuracy": r.accuracy.as_dict() if r.accuracy else None,
                           "files": files}
    return {"folders": folders}
