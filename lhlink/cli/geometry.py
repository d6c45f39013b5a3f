"""``lhlink geometry upload|download|verify|estimate``: base-station configuration to and from a
Crazyflie or compared with a file, and its geometry estimated with cflib's solver (cfclient's
wizard)."""
from __future__ import annotations

import sys
from pathlib import Path

from lhlink.protocol import output, system_config

from ..device import base_stations, geometry_estimate
from ..device.hand import HandClient, hand_near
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
    est = actions.add_parser(
        "estimate", help="estimate the base stations' geometry with cflib's solver",
        description="cfclient's geometry wizard on the command line, through cflib's own "
                    "classes: the Crazyflie at the origin, 1 m along +x, on the floor elsewhere, "
                    "then held still at places in the flight space; each measurement says the "
                    "stations it saw and the sweeps it kept. cflib's initial estimator, solver, "
                    "aligner and scaler turn the samples into station poses; the solver's "
                    "residuals are printed, and the geometry is written with the calibrations "
                    "the Crazyflie holds as a system-config.yaml that cfclient and 'lhlink "
                    "geometry upload' take. Against a mock with a hand (lhlink mock --control) "
                    "the hand moves the Crazyflie and nobody is asked.")
    est.add_argument("uri", nargs="?", help="the Crazyflie (optional with --samples and --calibs)")
    est.add_argument("-o", "--output", type=Path, required=True, metavar="SYSTEM_CONFIG")
    est.add_argument("--force", action="store_true", help="overwrite the output files if they exist")
    est.add_argument("--hand", metavar="[HOST:]PORT",
                     help="the mock's hand to move the Crazyflie with (default: the one at a "
                          "loopback udp:// URI's port number, if it serves one)")
    est.add_argument("--no-hand", action="store_true",
                     help="ask a person at each step even when a mock's hand is found")
    est.add_argument("--space", type=int, default=geometry_estimate.SPACE_SAMPLES, metavar="N",
                     help="with a hand: places in the flight space to sample (default "
                          f"{geometry_estimate.SPACE_SAMPLES})")
    est.add_argument("--samples", type=Path, metavar="SESSION",
                     help="solve the samples of a recording instead of measuring: a cfclient "
                          "geometry session file (lh_geo_*.yaml) or --save-samples' file")
    est.add_argument("--save-samples", type=Path, metavar="SESSION",
                     help="also write the samples measured, in cfclient's session format")
    est.add_argument("--calibs", type=Path, metavar="SYSTEM_CONFIG",
                     help="with --samples and no URI: the system type and calibrations to write "
                          "beside the geometry")
    est.add_argument("--json", action="store_true", help="print the result as JSON")
    add_link_options(est)
    est.set_defaults(run=run_estimate)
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


def _hand(text: str) -> HandClient:
    host, _, port = text.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise CliError(f"--hand {text}: [HOST:]PORT, a TCP port 1-65535")
    return HandClient(host or "127.0.0.1", int(port))


def _prompt(step: str, instruction: str) -> bool:
    """Ask a person at the terminal; False when they are done with the step (or at EOF)."""
    again = step in ("xy plane", "space")
    ask = "Enter to measure, d when done" if again else "Enter to measure, q to give up"
    try:
        answer = input(f"{step}: {instruction}. {ask}: ")
    except EOFError:
        return False
    return answer.strip().lower() not in ("d", "q", "done", "quit")


def run_estimate(args) -> int:
    for path, force in ((args.output, args.force), (args.save_samples, args.force)):
        if path is not None:
            output.check(path, force)
    if args.space < 0:
        raise CliError(f"--space {args.space}: 0 or more places")
    if args.samples is not None and args.uri is None and args.calibs is None:
        raise CliError("--samples without a URI needs --calibs SYSTEM_CONFIG for the "
                       "calibrations to write")
    if args.samples is not None:
        result = geometry_estimate.solve(geometry_estimate.load_samples(args.samples))
        if args.uri is None:
            calibrated = system_config.load(args.calibs)
        else:
            with open_device(args) as device:
                calibrated = base_stations.read(device)
        missing = sorted(set(result.geometries) - set(calibrated.calibrations))
        if missing:
            raise CliError(f"no calibration for stations {missing} "
                           f"({args.calibs or args.uri} has {calibrated.stations})")
        config = result.config(calibrated)
        source = f"{args.calibs}'s" if args.uri is None else "the Crazyflie's"
        print(f"{args.samples}: {len(result.solution.samples)} samples")
    else:
        if args.uri is None:
            raise CliError("a URI to measure with, or --samples SESSION to solve a recording")
        hand = None if args.no_hand else (_hand(args.hand) if args.hand else hand_near(args.uri))
        tell = sys.stderr if args.json else sys.stdout  # stdout: the JSON alone
        prompt = None
        if hand is None:
            if not sys.stdin.isatty():
                raise CliError("no mock's hand for this link and no terminal to ask at: run it "
                               "in a terminal, give --hand PORT, or solve a recording with "
                               "--samples SESSION")
            prompt = _prompt
        else:
            print(f"the mock's hand at {hand.where_to} moves the Crazyflie", file=tell, flush=True)
        try:
            with open_device(args) as device:
                result, config = geometry_estimate.estimate(
                    device, hand=hand, prompt=prompt, space=args.space,
                    say=lambda line: print(line, file=tell, flush=True))
        finally:
            if hand is not None:
                hand.close()
        if args.save_samples is not None:
            result.save_samples(args.save_samples, args.force)
        source = "the Crazyflie's"
    system_config.dump(config, args.output, args.force)
    if args.json:
        r = result.residuals
        print_json({"stations": {sid: {"origin": [float(v) for v in g.origin],
                                       "rotation": [[float(v) for v in row] for row in g.rotation]}
                                 for sid, g in config.geometries.items()},
                    "converged": result.converged, "samples_kept": result.samples_kept,
                    "residual_rms_m": r.rms_m, "residual_max_m": r.max_m, "residual_n": r.n,
                    "crossing_beam_mean_m": r.crossing_mean_m,
                    "crossing_beam_max_m": r.crossing_max_m, "output": str(args.output)})
        return 0
    print(("cflib's solver converged; " if result.converged else
           "cflib's solver did not converge (the geometry may still do); ") +
          result.residuals.line())
    for sid, g in config.geometries.items():
        x, y, z = (float(v) for v in g.origin)
        print(f"  station {sid}: at ({x:.3f}, {y:.3f}, {z:.3f}) m")
    print(f"{args.output}: LH{config.system_type}, stations {config.stations} (geometry "
          f"estimated, calibration {source})")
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
