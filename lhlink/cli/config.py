"""``lhlink config check|write``: the uSD card's ``config.txt``, checked or written before a recording."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import usdconfig

from ..analysis.recording_setup import capabilities, check, notes, paper_setup
from ..protocol.firmware import (BUILDS, CROSSING_BEAM, DATASET_BUILD, FIRMWARE_RELEASE,
                                 LIGHTHOUSE_METHODS)
from .common import print_json


def add_parser(sub) -> None:
    p = sub.add_parser("config", help="check or write the uSD card's config.txt",
                       description="Check a uSD-deck config.txt as a firmware build reads it, or "
                                   "write the paper's recording set-up for a build.")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    c = actions.add_parser("check", help="what the firmware would skip and what lhlink can compute",
                           description="Report every line the firmware build would skip or "
                                       "refuse (its triggers; log variables as in firmware "
                                       f"{FIRMWARE_RELEASE}'s table) and which analyses a "
                                       "recording with this config supports on it. Exit status "
                                       "1 when the firmware would skip something.")
    c.add_argument("file", type=Path, metavar="FILE")
    _firmware_option(c)
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.set_defaults(run=run_check)
    w = actions.add_parser("write", help="write the paper's recording set-up",
                           description="Write the paper's recording set-up in the triggers "
                                       "of a firmware build: 100 Hz state and IMU, LED sync "
                                       "events, the raw sweep angles and frames where the build "
                                       "logs them, and the crossing beam's estimates (on "
                                       f"{DATASET_BUILD} the config.txt the dataset was recorded "
                                       f"with; on {FIRMWARE_RELEASE} estPosition with "
                                       "lighthouse.x/y/z/delta and the angles they came from, "
                                       "estSweepAngle and estYawError for the EKF).")
    w.add_argument("file", type=Path, metavar="FILE")
    _firmware_option(w)
    w.add_argument("--method", choices=sorted(LIGHTHOUSE_METHODS), default=CROSSING_BEAM,
                   help=f"the onboard estimator the recording will use (default {CROSSING_BEAM})")
    w.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    w.set_defaults(run=run_write)


def _firmware_option(p) -> None:
    p.add_argument("--firmware", choices=BUILDS, default=FIRMWARE_RELEASE,
                   metavar="|".join(BUILDS),
                   help=f"the firmware build the Crazyflie runs (default {FIRMWARE_RELEASE}; "
                        f"{DATASET_BUILD}: the dataset's, whose card logs lhAngle, lhUartFrame "
                        "and lhCrossingBeam)")


def run_check(args) -> int:
    config = usdconfig.load(args.file)
    build = args.firmware
    problems, remarks = check(config, build), notes(config, build)
    caps = capabilities(config, build)
    if args.json:
        print_json({"firmware": build,
                    "problems": [{"line": p.line, "message": p.message} for p in problems],
                    "notes": [{"line": p.line, "message": p.message} for p in remarks],
                    "capabilities": {c.name: c.possible for c in caps}})
    else:
        for p in problems:
            print(f"{args.file}: {p}")
        for p in remarks:
            print(f"{args.file}: note: {p}")
        print(f"{args.file}: {len(problems) or 'no'} problem{'s' * (len(problems) != 1)} for firmware "
              f"{build}; a recording with it supports:")
        for c in caps:
            print(f"  {'yes' if c.possible else 'NO ':<4}{c.name}" + ("" if c.possible else
                                                                     f" (needs {c.needs})"))
    return 1 if problems else 0


def run_write(args) -> int:
    usdconfig.dump(paper_setup(args.method, args.firmware), args.file, args.force)
    print(f"{args.file}: the paper's {args.method} recording set-up for firmware {args.firmware}")
    return 0
