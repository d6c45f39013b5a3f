"""Analyse recording folders (``logNN`` + ``mocapNN.npy`` + ``system-config.yaml``) into the paper's tables.

The folder I/O around :mod:`lhlink.analysis.core`: a file that cannot be
analysed (a missing mocap file, no LED sync events, a bad log) is named in
the result's ``problems``, one line each, and the other files are still
analysed. What the walk leaves out on purpose (motion capture with no log to
compare it with, folders without logs) is named too, in ``left_out`` and
:func:`left_out`: not a failure, but nothing is dropped without a word.
"""
from __future__ import annotations

import multiprocessing
import sys
from queue import Empty
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import recording, swarm as swarm_file, system_config, usdlog
from lhlink.protocol.errors import FormatError

from ..errors import LhlinkError
from ..estimate import quality as estimate_quality
from ..estimate.registry import ONBOARD, Estimator
from ..estimate.replays import estimates
from ..estimate.series import CROSSING_BEAM, EstimateSeries, log_build
from ..estimate.system import LighthouseSystem
from .core import quality as quality_core
from .core.alignment import Alignment, AlignmentInput, align, search_offsets, sync_events
from .core.metrics import Accuracy, Precision, accuracy, is_stationary, precision
from .core.separation import estimated_track, separation, track


@dataclass
class FileResult:
    """One log: its estimates, mocap, and (for a moving track) alignment and accuracy."""

    name: str
    series: EstimateSeries
    mocap: mocap_format.Mocap | None
    alignment: Alignment | None
    duration_s: float
    problems: list[str] = field(default_factory=list)  # why it was not aligned, if it was not
    quality: dict | None = None  # crossing beam: how well the score and delta predict errors
    still: bool = False  # the motion capture stands still: precision only, nothing to align
    build: str | None = None  # the firmware build that wrote it (from its header; None: unknown)

    @property
    def accuracy(self) -> Accuracy | None:
        return self.alignment.accuracy if self.alignment is not None else None


@dataclass
class FolderResult:
    name: str
    path: Path
    files: list[FileResult] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)  # files not analysed on purpose, and why
    stationary: bool = False
    precision: Precision | None = None
    mocap_precision: Precision | None = None
    accuracy: Accuracy | None = None

    @property
    def duration_s(self) -> float:
        return float(sum(f.duration_s for f in self.files))

    @property
    def builds(self) -> list[str]:
        """The firmware builds its files were written by, as far as their headers tell."""
        return sorted({f.build for f in self.files if f.build is not None})


def scenario_folders(path: Path) -> list[Path]:
    """The recording folders at ``path``: itself if it holds ``logNN`` files, else each of its
    sub-folders that does, looked for in ``data/`` first (the public dataset's repository
    keeps its scenario folders there, and ``config.txt`` beside ``data/``)."""
    path = Path(path)
    if not path.is_dir() or recording.logs(path):
        return [path]
    found = sorted(p for p in _base(path).iterdir() if p.is_dir() and recording.logs(p))
    return found or [path]


def _base(path: Path) -> Path:
    """Where a dataset's scenario folders are: its ``data/`` if it has one."""
    return path / "data" if (path / "data").is_dir() else path


def left_out(path: Path) -> list[str]:
    """What :func:`scenario_folders` leaves out of ``path``, and why, one line each (one line
    per reason when more than a few folders share it): the sub-folders without logs, those
    that hold motion capture first. Hidden folders are passed over without a word."""
    path = Path(path)
    if not path.is_dir() or recording.logs(path):
        return []
    base = _base(path)
    skipped = [p for p in sorted(base.iterdir())
               if p.is_dir() and not p.name.startswith(".") and not recording.logs(p)]
    with_mocap = [p for p in skipped if recording.mocaps(p)]
    empty = [p for p in skipped if p not in with_mocap]
    lines = []
    if len(with_mocap) > GROUP_ABOVE:
        lines.append(f"left out {len(with_mocap)} folders of {base} "
                     f"({_names(with_mocap)}): motion capture but no logNN to compare it with")
    else:
        lines += [f"left out {p}: motion capture ({len(recording.mocaps(p))} mocapNN.npy) but "
                  "no logNN to compare it with" for p in with_mocap]
    if len(empty) > GROUP_ABOVE:
        lines.append(f"left out {len(empty)} folders of {base} ({_names(empty)}): no logNN files")
    else:
        lines += [f"left out {p}: no logNN files" for p in empty]
    return lines


def _unpaired_mocap(folder: Path, logs: list[Path]) -> list[str]:
    """The line naming ``folder``'s motion-capture files that no log there belongs to."""
    paired = {recording.mocap_for(log).name for log in logs}
    alone = [p for p in recording.mocaps(folder) if p.name not in paired]
    if not alone:
        return []
    if len(alone) == 1:
        log = recording.log_name(recording.number_of(alone[0].stem))
        return [f"left out {alone[0]}: no {log} beside it"]
    return [f"left out {len(alone)} motion-capture files of {folder} ({_names(alone)}): "
            "no logNN of their numbers beside them"]


GROUP_ABOVE = 3
"""More left-out folders than this for one reason share one line."""
_LISTED = 6  # names a grouped line spells out


def _names(paths: list[Path]) -> str:
    shown = ", ".join(p.name for p in paths[:_LISTED])
    return shown + (f" and {len(paths) - _LISTED} more" if len(paths) > _LISTED else "")


def analyze_file(path: Path, estimator: Estimator = ONBOARD, system: LighthouseSystem | None = None,
                 quality_gate: float | None = None, report_quality: bool = True,
                 log: usdlog.UsdLog | None = None) -> FileResult:
    """One log and its mocap file. A log that yields no estimates raises LhlinkError (a
    FormatError when malformed); a missing mocap file or sync event only leaves it unaligned,
    with the reason in ``problems``. Onboard crossing-beam estimates get a quality score
    (:mod:`lhlink.estimate.quality`) when ``system`` is known; ``quality_gate`` drops those
    scoring above it before the alignment. Without ``report_quality`` (and a gate) the score is
    not computed: its motion term replays the log's frames, the bulk of an analysis's time.
    ``log``: the file already decoded, for a caller that reads it for more."""
    path = Path(path)
    log = usdlog.load(path) if log is None else log
    series = estimates(log, estimator, system)
    problems = []
    mocap_path = recording.mocap_for(path)
    mocap = alignment = None
    try:
        start, end = sync_events(log)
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
    # a stationary track pins no rotation down: its "accuracy" would measure only noise
    still = mocap is not None and is_stationary(mocap.position)
    aligns = start is not None and mocap is not None and not still
    scores = gated = None
    if estimator.onboard and series.kind == CROSSING_BEAM and system is not None and \
            (report_quality and aligns or quality_gate is not None):  # for the report or the gate
        found = estimate_quality.onboard_features(log, system)
        if found is not None and len(found.layout_mm) == len(series):
            scores = estimate_quality.score(found)
    if quality_gate is not None and scores is not None:
        keep = ~(scores > quality_gate)
        gated = int((~keep).sum())
        series = EstimateSeries(series.kind, series.t_ms[keep], series.position[keep],
                                series.delta[keep], series.angle_t_ms)
        scores = scores[keep]
    if mocap is not None:
        duration_s = (mocap.t_ms[-1] - mocap.t_ms[0]) / 1000
        if aligns:
            pair = AlignmentInput(series, mocap, start, end)
            alignment = align(pair, search_offsets(pair)[0])
    quality = None
    if scores is not None:
        quality = {"gated": gated} if gated is not None else {}
        if alignment is not None:
            used = alignment.index[alignment.valid]
            quality.update(quality_core.report(scores[used], series.delta[used], alignment.error_m))
    return FileResult(path.name, series, mocap, alignment, duration_s, problems, quality, still,
                      log_build(log))


def analyze_folder(folder: Path, estimator: Estimator = ONBOARD,
                   quality_gate: float | None = None, report_quality: bool = True) -> FolderResult:
    """Table II, Table III and accuracy of one folder's recordings (``quality_gate`` and
    ``report_quality``: see :func:`analyze_file`)."""
    return analyze_folders([folder], estimator, quality_gate, report_quality)[0]


def analyze_folders(folders: list[Path], estimator: Estimator = ONBOARD,
                    quality_gate: float | None = None, report_quality: bool = True,
                    jobs: int = 1, on_file: Callable[[], None] | None = None) -> list[FolderResult]:
    """:func:`analyze_folder` of each folder, their files spread over ``jobs`` processes (the
    largest first, so that no process is left with a long one at the end). The results are
    the same as one file at a time: each file is analysed on its own, and the folders' figures
    are put together here in the files' order. ``on_file()`` is called as each file is done
    (a progress bar)."""
    plans = [_plan(Path(folder), estimator) for folder in folders]
    tasks = [(path, estimator, system, quality_gate, report_quality)
             for _, system, logs in plans for path in logs]
    outcomes = _run(tasks, jobs, on_file)
    results = []
    for result, _, logs in plans:
        results.append(_finish(result, [outcomes[path] for path in logs]) if logs else result)
    return results


def _plan(folder: Path, estimator: Estimator) -> tuple[FolderResult, LighthouseSystem | None, list[Path]]:
    """A folder's result before its files (what stops it, what it leaves out), its stations
    and its logs to analyse (none: the result is final)."""
    result = FolderResult(folder.name, folder)
    if not folder.is_dir():
        result.problems.append(f"{folder}: not a folder")
        return result, None, []
    system = None
    config_path = folder / recording.SYSTEM_CONFIG
    if config_path.exists():
        try:
            system = LighthouseSystem.from_config(system_config.load(config_path))
        except FormatError as e:
            if not estimator.onboard:  # onboard estimates only lose their quality score
                result.problems.append(str(e))
    logs = recording.logs(folder)
    if not logs:
        result.problems.append(f"{folder}: no logNN files")
        return result, system, []
    result.left_out = _unpaired_mocap(folder, logs)
    return result, system, logs


def _outcome(path: Path, estimator: Estimator, system: LighthouseSystem | None,
             quality_gate: float | None, report_quality: bool) -> FileResult | str:
    """:func:`analyze_file`, or the line saying why it could not (a malformed log among them)."""
    try:
        return analyze_file(path, estimator, system, quality_gate, report_quality)
    except LhlinkError as e:
        return f"{path}: {e}"


def _run(tasks: list[tuple], jobs: int, on_file: Callable[[], None] | None) -> dict:
    """Each task's :func:`_outcome`, by its path: here one after the other, or in ``jobs``
    processes (this one among them where it can fork: the others take the next file as this one
    does, from one counter, and send their outcomes back)."""
    done = on_file or (lambda: None)
    outcomes = {}
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            outcomes[task[0]] = _outcome(*task)
            done()
        return outcomes
    largest_first = sorted(tasks, key=lambda task: -_size(task[0]))
    context = _context()
    if context.get_start_method() == "fork":
        return _run_forked(largest_first, min(jobs, len(tasks)), context, done)
    try:
        with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=context) as pool:
            futures = {pool.submit(_outcome, *task): task[0] for task in largest_first}
            for future in as_completed(futures):
                outcomes[futures[future]] = future.result()
                done()
    except BrokenProcessPool as e:  # a worker killed (out of memory, a signal)
        raise LhlinkError(f"a process analysing the files stopped ({e}); "
                          "try --jobs 1") from None
    return outcomes


def _run_forked(tasks: list[tuple], jobs: int, context, done: Callable[[], None]) -> dict:
    """:func:`_run` over ``jobs`` processes, this one and ``jobs - 1`` forked: each takes the
    next task of ``tasks`` from a shared counter until none is left; the forked ones put
    ``(index, outcome)`` on a queue, then None."""
    counter, queue = context.Value("i", 0), context.Queue()
    workers = [context.Process(target=_take_tasks, args=(tasks, counter, queue), daemon=True)
               for _ in range(jobs - 1)]
    for worker in workers:
        worker.start()
    outcomes: dict = {}
    try:
        for k, outcome in _taken(tasks, counter):
            outcomes[tasks[k][0]] = outcome
            done()
        running = len(workers)
        while running:
            try:
                item = queue.get(timeout=1.0)
            except Empty:
                if any(w.exitcode not in (None, 0) for w in workers):
                    raise LhlinkError("a process analysing the files stopped; try --jobs 1") from None
                continue
            if item is None:
                running -= 1
                continue
            outcomes[tasks[item[0]][0]] = item[1]
            done()
    finally:
        for worker in workers:
            if worker.is_alive():
                worker.terminate()
            worker.join()
    return outcomes


def _taken(tasks: list[tuple], counter):
    """``(index, outcome)`` of each task this process takes from ``counter``."""
    while True:
        with counter.get_lock():
            k = counter.value
            counter.value = k + 1
        if k >= len(tasks):
            return
        yield k, _outcome(*tasks[k])


def _take_tasks(tasks: list[tuple], counter, queue) -> None:
    """A forked process's part of :func:`_run_forked`."""
    for item in _taken(tasks, counter):
        queue.put(item)
    queue.put(None)
    queue.close()
    queue.join_thread()


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _context():
    """Processes forked where that is safe and cheap: on Linux, from a process running one
    thread (the children have lhlink and numpy imported already; a lock another thread held
    would stay held in them, as in a notebook's kernel). Else each process starts a fresh
    interpreter: forked from a server that imported lhlink once, where there is one."""
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return multiprocessing.get_context("spawn")


def _finish(result: FolderResult, outcomes: list[FileResult | str]) -> FolderResult:
    """Table II, Table III and accuracy of a folder from its files' outcomes, in their order."""
    for outcome in outcomes:
        if isinstance(outcome, str):
            result.problems.append(outcome)
            continue
        result.files.append(outcome)
        result.problems.extend(outcome.problems)
    if not result.files:
        return result
    mocaps = [f.mocap for f in result.files if f.mocap is not None]
    result.stationary = bool(mocaps) and all(f.still for f in result.files if f.mocap is not None)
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
                      "estimates_per_s": r.precision.per_s,
                      "mocap_jitter_mm": r.mocap_precision.jitter_mm if r.mocap_precision else None}
        files = {}
        for f in r.files:
            if f.alignment is None:
                continue
            files[f.name] = {**f.accuracy.as_dict(), "offsets_ms": list(f.alignment.offsets_ms),
                             "rotation": f.alignment.rotation.tolist(),
                             "translation": f.alignment.translation.tolist()}
            if f.quality is not None:
                files[f.name]["quality"] = f.quality
        folders[r.name] = {"stationary": r.stationary,
                           "table2": {"files": len(r.files), "duration_s": r.duration_s,
                                      "firmware": r.builds},
                           "table3": table3,
                           "accuracy": r.accuracy.as_dict() if r.accuracy else None,
                           "files": files}
    return {"folders": folders}


def swarm_separations(folder: Path, results: list[FolderResult]) -> list:
    """The pairwise separations of a swarm session's members (``folder`` holds ``swarm.txt`` and
    one analysed recording folder per member), log by log: ``[(log name, Separation)]``."""
    members = [m.name for m in swarm_file.load(Path(folder) / swarm_file.FILE_NAME)]
    by_member = {r.name: {f.name: f for f in r.files if f.alignment is not None and f.mocap is not None}
                 for r in results if Path(r.path).parent == Path(folder) and r.name in members}
    found = []
    for i, a in enumerate(members):
        for b in members[i + 1:]:
            for log in sorted(set(by_member.get(a, {})) & set(by_member.get(b, {}))):
                fa, fb = by_member[a][log], by_member[b][log]
                pair = separation(a, b, track(fa.mocap), track(fb.mocap),
                                  estimated_track(fa.mocap, fa.alignment),
                                  estimated_track(fb.mocap, fb.alignment))
                if pair is not None:
                    found.append((log, pair))
    return found
