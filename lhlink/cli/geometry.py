"""``lhlink geometry upload|download|verify``: base-station configuration to and from a Crazyflie,
or compared with a file."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import output, system_config

from ..device import base_stations
from .common import CliError, add_link_options, open_device, print_json, say


def add_parser(sub) -> None:
    p = sub.add_parser("geometry", help="upload or download base-station geometry and calibration",
                       description="Move a cfclient system-config.yaml to or from a Crazyflie's "
                                   "Lighthouse memory.")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    up = actions.add_parser("upload", help="write a system-config.yaml to the Crazyflie",
                            description="Validate the file, set the system type, write every "
                                        "station's geometry and calibration, read them back "
                                        "and compare, and persist to flash on request.")
    up.add_argument("uri")
    up.add_argument("config", type=Path, metavar="SYSTEM_CONFIG")
    up.add_argument("--persist", action="store_true", help="also store it in the Crazyflie's flash")
    up.add_argument("--json", action="store_true", help="print the result as JSON")
    add_link_options(up)
    up.set_defaults(run=run_upload)
    down = actions.add_parser("download", help="save the Crazyflie's configuration to a file",
                              description="Save the Crazyflie's system type, geometries and "
                                          "calibrations as a system-config.yaml that cfclient "
                                          "and cflib load.")
    down.add_argument("uri")
    down.add_argument("-o", "--output", type=Path, required=True, metavar="FILE")
    down.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    add_link_options(down)
    down.set_defaults(run=run_download)
    check = actions.add_parser("verify", help="compare the Crazyflie's configuration with a file",
                               description="Read the Crazyflie's system type, geometries and "
                                           "calibrations and compare them with a "
                                           "system-config.yaml's, every station of the file. "
                                           "Exit status 1 when they differ.")
    check.add_argument("uri")
    check.add_argument("config", type=Path, metavar="SYSTEM_CONFIG")
    add_link_options(check)
    check.set_defaults(run=run_verify)


def run_upload(args) -> int:
    config = system_config.load(args.config)
    for what, part in (("geometry (geos)", config.geometries), ("calibration (calibs)", config.calibrations)):
        if not part:
            raise CliError(f"{args.config}: no base-station {what} to upload")
    with open_device(args) as device:
        result = base_stations.upload(device, config, persist=args.persist)
    if args.json:
        print_json(result)
    else:
        persisted = " and persisted to flash" if result["persisted"] else ""
        print(f"{args.uri}: LH{result['system_type']}, geometry of stations {result['geometries']}, "
              f"calibration of {result['calibrations']} written, read back equal{persisted}")
    if result["received"] == []:
        say(f"warning: the Crazyflie receives no LH{result['system_type']} base station "
            "(lighthouse.bsReceive is 0): are the stations on, in view, and of this system? "
            "The deck decodes only the configured system's light")
    return 0


def run_download(args) -> int:
    output.check(args.output, args.force)
    with open_device(args) as device:
        config = base_stations.read(device)
    system_config.dump(config, args.output, args.force)
    print(f"{args.output}: LH{config.system_type}, stations {config.stations}")
    return 0


def run_verify(args) -> int:
    config = system_config.load(args.config)
    with open_device(args) as device:
        found = base_stations.read(device)
    problems = base_stations.differences(config, found)
    for problem in problems:
        print(f"{args.uri}: {problem} differs from {args.config}")
    if not problems:
        print(f"{args.uri}: LH{found.system_type}, geometry of stations "
              f"{sorted(config.geometries)}, calibration of {sorted(config.calibrations)} as in "
              f"{args.config}")
    return 1 if problems else 0
