"""``lhlink calibrate DIR... --config CFG -o REFINED.yaml``: base-station geometry refined from
motion capture, as a system-config.yaml that cfclient and lhlink geometry upload accept."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import output, system_config

from ..analysis.calibrate import refine_folders
from .common import print_json


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="refine base-station geometry from motion capture",
                       description="Fit the second station's pose to the recordings' aligned "
                                   "motion-capture tracks (crossing beam from the logged "
                                   "sweep angles) and write the refined configuration.")
    p.add_argument("folders", nargs="+", type=Path, metavar="DIR",
                   help="recording folders with moving logNN and mocapNN.npy")
    p.add_argument("--config", type=Path, required=True, metavar="SYSTEM_CONFIG",
                   help="the configuration the recordings were made with")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="REFINED.yaml")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    p.set_defaults(run=run)


def run(args) -> int:
    output.check(args.output, args.force)
    config = system_config.load(args.config)
    result = refine_folders(args.folders, config)
    system_config.dump(result.config, args.output, args.force)
    summary = {"output": str(args.output), "station": result.station,
               "moved_mm": result.moved_mm, "turned_deg": result.turned_deg,
               "samples": result.samples,
               "rms_before_mm": result.rms_before_mm, "rms_after_mm": result.rms_after_mm,
               "marker_offset_mm": result.marker_offset_mm}
    if args.json:
        print_json(summary)
    else:
        offset = ("the deck stayed level: marker offset not told apart" if result.marker_offset_mm is None
                  else "markers at (" + ", ".join(f"{v:.1f}" for v in result.marker_offset_mm)
                  + ") mm from the deck's centre, body frame")
        print(f"{args.output}: station {result.station} moved {result.moved_mm:.1f} mm and turned "
              f"{result.turned_deg:.3f} deg; {result.samples} aligned estimates, residual "
              f"{result.rms_before_mm:.1f} -> {result.rms_after_mm:.1f} mm RMS; {offset}")
    return 0
