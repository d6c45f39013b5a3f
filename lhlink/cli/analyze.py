"""``lhlink analyze DIR [DIR ...]``: the paper's tables (and figures) for dataset folders."""
from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict
from pathlib import Path

from lhlink.protocol import output, recording
from lhlink.protocol import swarm as swarm_file

from ..analysis.folders import (FolderResult, analyze_folders, left_out, scenario_folders,
                               swarm_separations, to_json)
from ..estimate import registry
from ..estimate.registry import Estimator
from .common import CliError, EstimatorOption, json_text, progress


def add_parser(sub) -> None:
    p = sub.add_parser("analyze", help="accuracy and precision of dataset folders",
                       description="Align Lighthouse estimates with motion capture and print "
                                   "the paper's Tables II and III and accuracy per file and "
                                   "folder. Exit status 1 when some file could not be analysed.")
    p.add_argument("folders", nargs="+", type=Path, metavar="DIR",
                   help="folder with logNN, mocapNN.npy and system-config.yaml, or a dataset "
                        "whose sub-folders (or data/ sub-folders) are such folders")
    p.add_argument("--estimator", action=EstimatorOption, among=registry.ESTIMATORS,
                   default=registry.ONBOARD,
                   help="the logged onboard estimates (default) or an offline replay (see "
                        "lhlink replay --help)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results as JSON (with, "
                   "per crossing-beam file, how well delta and the quality score predict errors "
                   "over 5 cm)")
    p.add_argument("--quality-gate", type=float, metavar="MM",
                   help="drop onboard crossing-beam estimates whose quality score (the four "
                        "sensors' crossing points' departure from the deck's layout, mm) is above "
                        "MM before the figures")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--report", type=Path, metavar="FILE.html",
                   help="write the tables, figures and how each was obtained as one "
                        "self-contained HTML page (it loads nothing from the network)")
    p.add_argument("--export-tum", type=Path, metavar="DIR",
                   help="write each log's estimate and ground-truth trajectories for evo (TUM "
                        "format), raw (each in its own clock and frame) and aligned, with the "
                        "attitude where it is known; each file's header says what it holds")
    p.add_argument("--jobs", type=int, metavar="N", default=_cores(),
                   help="analyse this many files at once, each in its own process (default: "
                        "the cores, here %(default)s); the results are the same as with 1")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(run=run)


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run(args) -> int:
    for path in (args.json, args.report):
        if path:
            output.check(path, args.force)
    if args.quality_gate is not None and not args.quality_gate > 0:
        raise CliError(f"--quality-gate {args.quality_gate}: millimetres above 0")
    if args.jobs < 1:
        raise CliError(f"--jobs {args.jobs}: a number of processes, 1 or more")
    folders = [f for given in args.folders for f in scenario_folders(given)]
    bar = _FileProgress(sum(len(recording.logs(f)) for f in folders if f.is_dir()))
    results = analyze_folders(folders, args.estimator, args.quality_gate,
                              # only --json and --report show it
                              report_quality=args.json is not None or args.report is not None,
                              jobs=args.jobs, on_file=bar.step)
    bar.close()
    # what was left out on purpose is said, but is no failure: it does not set the exit status
    notes = [n for given in args.folders for n in left_out(given)] + \
        [n for r in results for n in r.left_out]
    if not any(r.files for r in results):
        problems = [problem for r in results for problem in r.problems]
        _print_notes(notes + problems[:-1])
        # each problem names what and where: the last one is the error itself
        raise CliError(problems[-1] if problems else "nothing could be analysed")
    _print_tables(results)
    if args.quality_gate is not None:
        _print_gate(results, args.quality_gate)
    swarms, swarm_problems = _swarms(args.folders, results)
    for given, pairs in swarms.items():
        _print_separations(given, pairs)
    if args.json:
        document = to_json(results)
        if swarms:
            document["swarms"] = {given: [{"log": log, **asdict(pair)} for log, pair in pairs]
                                  for given, pairs in swarms.items()}
        output.write(args.json, json_text(document), args.force)
    if args.report:
        _write_report(results, args, swarms, notes)
    if args.plots:
        _write_plots(results, args.plots, args.force)
    if args.export_tum:
        _export_tum(results, args.export_tum, args.estimator, args.force)
    problems = [p for r in results for p in r.problems] + swarm_problems
    _print_notes(notes + problems)
    return 1 if problems else 0


class _FileProgress:
    """A bar of the files analysed, begun at the first one done: by then the processes that
    analyse them are started (forked before any thread of the bar's)."""

    def __init__(self, total: int):
        self.total, self.bar = total, None

    def step(self) -> None:
        if self.bar is None:
            self.bar = progress(None, "analysing", unit="file", total=self.total)
        self.bar.update()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _print_notes(lines: list[str]) -> None:
    for line in lines:
        print(f"lhlink analyze: {line}", file=sys.stderr)


def _swarms(folders: list[Path], results: list[FolderResult]) -> tuple[dict, list[str]]:
    """Each swarm session's separations (a folder holding ``swarm.txt``), and the swarm files
    that could not be read: their members' folders are analysed all the same."""
    swarms, problems = {}, []
    for given in folders:
        if (Path(given) / swarm_file.FILE_NAME).is_file():
            try:
                swarms[str(given)] = swarm_separations(given, results)
            except swarm_file.SwarmFileError as e:
                problems.append(f"{e}; no separations for {given}")
    return swarms, problems


def _fmt(value, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _print_tables(results: list[FolderResult]) -> None:
    print("Table II: recordings")
    print(f"  {'folder':<28}{'files':>6}{'duration [s]':>14}  firmware (from the logs' headers)")
    for r in results:
        print(f"  {r.name:<28}{len(r.files):>6}{r.duration_s:>14.1f}  {', '.join(r.builds) or '-'}")
    print("\nTable III: sample frequency (the paper's mean ± std of 1/dt, and estimates per second)"
          " and precision (jitter), every estimate of each whole log")
    print(f"  {'folder':<28}{'freq [Hz]':>16}{'per s':>8}{'jitter [mm]':>13}{'samples':>9}"
          f"{'mocap [mm]':>12}")
    for r in results:
        p, m = r.precision, r.mocap_precision
        if p is None:
            continue
        mark = "" if r.stationary else "   (moving: jitter not meaningful)"
        print(f"  {r.name:<28}{_fmt(p.freq_mean_hz, '.2f'):>8} ± {_fmt(p.freq_std_hz, '<5.2f')}"
              f"{_fmt(p.per_s, '.1f'):>8}{_fmt(p.jitter_mm, '.3f'):>13}{p.samples:>9}"
              f"{_fmt(m.jitter_mm if m else None, '.3f'):>12}{mark}")
    print("\nAccuracy after spatiotemporal alignment")
    print(f"  {'file':<34}{'points':>7}{'mean [m]':>10}{'rms':>9}{'median':>9}{'p95':>9}"
          f"{'max':>9}{'offsets start/end [ms]':>25}")
    for r in results:
        if r.stationary:
            print(f"  {r.name:<34}  stationary: the frame transform is not identifiable, "
                  "see the jitter in Table III")
            continue
        for f in r.files:
            if f.accuracy is None:
                continue
            a = f.accuracy
            o = f.alignment.offsets_ms
            print(f"  {r.name + '/' + f.name:<34}{a.n:>7}{a.mean_m:>10.4f}{a.rms_m:>9.4f}"
                  f"{a.median_m:>9.4f}{a.p95_m:>9.4f}{a.max_m:>9.4f}{o[0]:>13.2f} / {o[1]:.2f}")
        if r.accuracy is not None and len([f for f in r.files if f.accuracy]) > 1:
            a = r.accuracy
            print(f"  {r.name + ' (all)':<34}{a.n:>7}{a.mean_m:>10.4f}{a.rms_m:>9.4f}"
                  f"{a.median_m:>9.4f}{a.p95_m:>9.4f}{a.max_m:>9.4f}")


def _print_gate(results: list[FolderResult], gate: float) -> None:
    print(f"\nQuality gate: estimates scoring above {gate:g} mm dropped before the figures")
    for r in results:
        for f in r.files:
            if f.quality is not None and f.quality.get("gated") is not None:
                kept = len(f.series)
                print(f"  {r.name + '/' + f.name:<34}{f.quality['gated']:>7} of "
                      f"{kept + f.quality['gated']} dropped")


def _print_separations(folder: str, pairs: list) -> None:
    print(f"\nSwarm {folder}: separation of each pair (motion capture, and the aligned estimates)")
    if not pairs:
        print("  no pair of aligned flights (a stationary swarm has no aligned estimates)")
        return
    print(f"  {'pair':<24}{'log':>7}{'true min [m]':>14}{'est. min [m]':>14}"
          f"{'closer than estimated by up to [m]':>36}")
    for log, p in pairs:
        print(f"  {p.a + ' - ' + p.b:<24}{log:>7}{p.true_min_m:>14.3f}{p.estimated_min_m:>14.3f}"
              f"{max(p.worst_underestimate_m, 0.0):>36.4f}")


def _write_report(results: list[FolderResult], args, swarms: dict, notes: list[str]) -> None:
    from .. import __version__
    from ..analysis.report import html_report
    command = ["lhlink", "analyze", *map(str, args.folders), "--estimator", args.estimator.name]
    if args.quality_gate is not None:
        command += ["--quality-gate", f"{args.quality_gate:g}"]
    page = html_report(results, args.estimator, args.quality_gate, swarms, notes,
                       " ".join(command), f"lhlink {__version__}")
    output.write(args.report, page, args.force)


def _write_plots(results: list[FolderResult], folder: Path, force: bool) -> None:
    from ..analysis import figures
    jobs = [(folder / "accuracy_boxplot.png", lambda: figures.accuracy_boxplot(results))]
    for r in results:
        for f in r.files:
            if f.alignment is not None:
                jobs.append((folder / f"{r.name}_{f.name}_aligned.png",
                             lambda r=r, f=f: figures.aligned_track(r, f)))
    for path, _ in jobs:
        output.check(path, force)
    for path, draw in progress(jobs, "plotting", unit="figure"):
        png = draw()
        if png is not None:
            output.write(path, png, force)


def _export_tum(results: list[FolderResult], folder: Path, estimator: Estimator, force: bool) -> None:
    from ..analysis.tum_export import tum_files
    files = tum_files(results, estimator)
    for f in files:
        output.check(folder / f.name, force)
    for f in files:
        output.write(folder / f.name, f.text, force)
