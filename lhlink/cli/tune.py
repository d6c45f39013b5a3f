"""``lhlink tune DIR...``: the EKF's noise parameters, searched on recorded data."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import output

from ..analysis.tuning import recordings, split, tune
from .common import CliError, json_text, say


def add_parser(sub) -> None:
    p = sub.add_parser("tune", help="search the EKF's noise parameters on recorded folders",
                       description="Replay the EKF over the folders' logs with candidate noise "
                                   "parameters and keep what lowers the mean aligned error "
                                   "(moving files) plus the jitter (stationary files), relative "
                                   "to the firmware defaults. Alternate files are held out and "
                                   "reported separately.")
    p.add_argument("folders", nargs="+", type=Path, metavar="DIR")
    p.add_argument("--passes", type=int, default=1, help="coordinate-search passes (default 1)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the result as JSON")
    p.add_argument("--force", action="store_true", help="overwrite --json FILE")
    p.set_defaults(run=run)


def _fmt(summary) -> str:
    if summary is None:
        return "-"
    acc, jit = summary["accuracy_mean_m"], summary["jitter_mm"]
    parts = [f"accuracy {acc * 1000:.2f} mm" if acc is not None else None,
             f"jitter {jit:.3f} mm" if jit is not None else None]
    return ", ".join(p for p in parts if p)


def run(args) -> int:
    if args.json:
        output.check(args.json, args.force)
    recs = recordings(args.folders)
    if not recs:
        raise CliError("no logNN with a mocapNN.npy in the given folders")
    train, held = split(recs)
    say(f"training on {len(train)} files, holding out {len(held)}")
    result = tune(train, held, passes=args.passes, progress=say)
    print(f"{'parameter':<28}{'firmware default':>18}{'tuned':>14}")
    for name, value in result.defaults.items():
        print(f"{name:<28}{value:>18.4g}{result.best[name]:>14.4g}")
    print(f"\ntrain     defaults: {_fmt(result.train['defaults'])}\n"
          f"          tuned:    {_fmt(result.train['best'])}")
    print(f"held out  defaults: {_fmt(result.held_out['defaults'])}\n"
          f"          tuned:    {_fmt(result.held_out['best'])}")
    if args.json:
        output.write(args.json, json_text(result.__dict__), args.force)
    return 0
