"""Tune the EKF's noise parameters on recorded data, with a held-out check.

Objective, on the training files: the mean aligned error of the moving ones
plus the jitter of the stationary ones, each relative to the firmware
defaults' figure on the same files (so both count alike, and the defaults
score 2, or 1 when only one kind is present). The search is coordinate-wise
on a log scale: each parameter in turn is multiplied by each factor, keeping
a change when the objective falls. The held-out files are scored for the
defaults and the result, never searched on.
"""
from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import recording, system_config, usdlog

from ..estimate.ekf import EkfParams
from ..estimate.ekf_replay import replay_ekf
from ..estimate.system import LighthouseSystem
from .core.alignment import AlignmentInput, align, search_offsets, sync_events
from .core.metrics import is_stationary, precision

FACTORS = (0.5, 2.0)


@dataclass(frozen=True)
class Recording:
    log: Path
    mocap: Path
    config: Path

    @property
    def name(self) -> str:
        return f"{self.log.parent.name}/{self.log.name}"


@dataclass
class Score:
    name: str
    stationary: bool
    value: float  # jitter (mm) if stationary, else mean aligned error (m)


def recordings(folders: list[Path]) -> list[Recording]:
    out = []
    for folder in folders:
        for log in recording.logs(folder):
            mocap = recording.mocap_for(log)
            if mocap.exists():
                out.append(Recording(log, mocap, folder / recording.SYSTEM_CONFIG))
    return out


def split(recs: list[Recording]) -> tuple[list[Recording], list[Recording]]:
    """Alternate files of each folder train and held out; a folder's only file trains."""
    train, held = [], []
    by_folder: dict[Path, list[Recording]] = {}
    for r in recs:
        by_folder.setdefault(r.log.parent, []).append(r)
    for files in by_folder.values():
        train += files[::2]
        held += files[1::2]
    return train, held


def score(rec: Recording, params: EkfParams) -> Score:
    log = usdlog.load(rec.log)
    system = LighthouseSystem.from_config(system_config.load(rec.config))
    series = replay_ekf(log, system, params)
    track = mocap_format.load(rec.mocap)
    if is_stationary(track.position):
        return Score(rec.name, True, precision([series.t_ms], [series.position]).jitter_mm)
    pair = AlignmentInput(series, track, *sync_events(log))
    return Score(rec.name, False, align(pair, search_offsets(pair)[0]).mean_error_m)


def _score_all(args) -> list[Score]:
    recs, params = args
    return [score(r, params) for r in recs]


def _summary(scores: list[Score]) -> dict:
    acc = [s.value for s in scores if not s.stationary]
    jit = [s.value for s in scores if s.stationary]
    return {"accuracy_mean_m": float(np.mean(acc)) if acc else None,
            "jitter_mm": float(np.mean(jit)) if jit else None}


def objective(summary: dict, reference: dict) -> float:
    total = 0.0
    for key in ("accuracy_mean_m", "jitter_mm"):
        if summary[key] is not None and reference[key]:
            total += summary[key] / reference[key]
    return total


@dataclass
class TuneResult:
    defaults: dict
    best: dict
    train: dict  # summaries: "defaults", "best"
    held_out: dict
    history: list


def tune(train: list[Recording], held_out: list[Recording], passes: int = 1,
         factors=FACTORS, workers: int = 2, progress=lambda text: None) -> TuneResult:
    defaults = EkfParams()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        def run_many(param_list, recs):
            return [_summary(s) for s in pool.map(_score_all, [(recs, p) for p in param_list])]

        reference = run_many([defaults], train)[0]
        best, best_obj = defaults, objective(reference, reference)
        history = [{"params": defaults.tunable(), "objective": best_obj, **reference}]
        for _ in range(passes):
            for name in defaults.tunable():
                candidates = [dataclasses.replace(best, **{name: getattr(best, name) * f})
                              for f in factors]
                results = run_many(candidates, train)
                for cand, summary in zip(candidates, results):
                    obj = objective(summary, reference)
                    history.append({"params": cand.tunable(), "objective": obj, **summary})
                    progress(f"{name} = {getattr(cand, name):.4g}: objective {obj:.4f}")
                    if obj < best_obj:
                        best, best_obj = cand, obj
        held = run_many([defaults, best], held_out) if held_out else [None, None]
        best_train = run_many([best], train)[0]
    return TuneResult(defaults.tunable(), best.tunable(),
                      {"defaults": reference, "best": best_train},
                      {"defaults": held[0], "best": held[1]}, history)
