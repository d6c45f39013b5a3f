"""``lhlink replay LOG --config SYSTEM_CONFIG``: the onboard pipeline, offline, against what it logged."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from lhlink.protocol import output, system_config, usdlog
from lhlink.protocol.errors import FormatError

from ..analysis.core.rates import frames_versus_onboard
from ..estimate import registry, replay_v2
from ..estimate.crossing_beam_replay import check_system_type, compare, replay
from ..estimate.ekf_replay import compare_to_onboard, replay_ekf
from ..estimate.frames import replay_frames
from ..estimate.series import EKF, log_build
from ..estimate.system import LighthouseSystem
from .common import CliError, EstimatorOption, Retired, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="replay the onboard estimator from raw sweep angles",
                       description="Replay the Crazyflie's Lighthouse pipeline from a log's raw "
                                   "lhAngle events and compare it with the onboard results.")
    p.add_argument("log", type=Path, help="binary uSD log (logNN)")
    p.add_argument("--config", type=Path, required=True, metavar="SYSTEM_CONFIG",
                   help="cfclient system-config.yaml of the recording")
    p.add_argument("--estimator", action=EstimatorOption, among=registry.REPLAYS,
                   default=registry.CROSSING_BEAM_REPLAY,
                   help=f"estimator to replay (default: {registry.CROSSING_BEAM_REPLAY.name}): "
                        + "; ".join(f"{e.name}: {e.help}" for e in registry.REPLAYS.values()))
    p.add_argument("--from-frames", action=Retired, now=_from_frames_now)
    p.add_argument("--compensate-motion", action=Retired, nargs=0,
                   now=lambda _: f"--estimator {registry.FRAMES_COMPENSATED.name}")
    p.add_argument("--float64", action="store_true",
                   help="compute in float64 instead of the firmware's float32")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--out", type=Path, metavar="FILE",
                   help="write the replayed estimates (.npz or .csv by suffix)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.set_defaults(run=run)


def _from_frames_now(processor: str) -> str:
    """What replaced ``--from-frames PROCESSOR``: the estimator from frames through it."""
    found = [e.name for e in registry.REPLAYS.values() if e.pulse_processor is not None
             and not e.compensate_motion and e.pulse_processor.name == processor]
    names = found or [e.name for e in registry.REPLAYS.values() if e.pulse_processor is not None]
    return f"--estimator {' or '.join(names)} (with --compensate-motion: --estimator " \
           f"{registry.FRAMES_COMPENSATED.name})"


def load_inputs(log_path: Path, config_path: Path):
    try:
        log = usdlog.load(log_path)
    except FormatError as e:
        raise CliError(f"{log_path}: {e}") from None
    return log, LighthouseSystem.from_config(system_config.load(config_path))


def run(args) -> int:
    if args.out and args.out.suffix not in (".npz", ".csv"):
        raise CliError(f"--out {args.out}: the suffix must be .npz or .csv")
    if args.out:
        output.check(args.out, args.force)
    log, system = load_inputs(args.log, args.config)
    try:
        return _run(args, log, system)
    except FormatError as e:  # a log that decodes but lacks what the replay reads (a field)
        raise CliError(f"{args.log}: {e}") from None


def _run(args, log, system) -> int:
    dtype = np.float64 if args.float64 else np.float32
    if args.estimator.pulse_processor is not None:
        return _run_frames(args, log, system, dtype)
    if args.estimator.kind == EKF:
        return _run_ekf(args, log, system, dtype)
    if replay_v2.is_v2_log(log):
        return _run_v2(args, log, system)
    result = replay(log, system, dtype)
    report = {"firmware": log_build(log), **compare(result, log, system)}
    agreement = report.get("corrected_angle", {}).get("frac_within_1e-6", 1.0)
    if agreement < 0.5:
        print(f"lhlink replay: warning: {args.config}'s calibration reproduces only "
              f"{agreement:.1%} of the logged corrected angles; is it this recording's config?",
              file=sys.stderr)
    if args.json:
        print_json(report)
    else:
        _print_report(args.log, report)
    if args.out:
        output.write(args.out, result.estimates.dumps(args.out.suffix), args.force)
    return 0


def _run_frames(args, log, system, dtype) -> int:
    chosen = args.estimator
    check_system_type(log, system)
    result = replay_frames(log, system, chosen.pulse_processor, dtype, chosen.compensate_motion)
    report = {"firmware": log_build(log), **frames_versus_onboard(result, log)}
    report["motion_compensated"] = chosen.compensate_motion
    if args.json:
        print_json(report)
    else:
        compensated = ", motion compensated" if chosen.compensate_motion else ""
        print(f"{args.log}{_built(report)}: crossing beam from {report['frames']} raw frames, "
              f"pulse processor {report['processor']}{compensated}: "
              f"{report['groups_used']} of {report['groups']} frame groups used")
        for name in ("from_frames", registry.ONBOARD.name):
            if name in report:
                r = report[name]
                print(f"  {name.replace('_', ' '):<12}{r['count']:>6} estimates, "
                      f"{r['per_s']:6.1f} per second; 1/dt {r['freq_mean_hz']:.1f} ± "
                      f"{r['freq_std_hz']:.1f} Hz; jitter {r['jitter_mm']:.3f} mm")
    if args.out:
        output.write(args.out, result.dumps(args.out.suffix), args.force)
    return 0


def _run_v2(args, log, system) -> int:
    """2026.08's crossing beam, from the angles logged with each ``estPosition``, against the
    positions logged with them."""
    check_system_type(log, system)
    est = replay_v2.crossing_beam(log, system)  # one per estPosition, beside what it logged
    c = replay_v2.crossing_beam_check(log, system, est)
    report = {"firmware": log_build(log), "crossing_beam": {
        "replayed_count": c.identical + c.differ, "onboard_count": c.logged,
        "identical": c.identical, "differ": c.differ, "uncomputed": c.uncomputed,
        "other_stations": list(c.other_stations), "max_err_m": c.max_err_m}}
    if args.json:
        print_json(report)
    else:
        print(f"{args.log}{_built(report)}: replay of the onboard crossing beam from the angles "
              f"of stations 0 and 1 logged with each estPosition: {_v2_summary(c)}")
    if args.out:
        output.write(args.out, est.dumps(args.out.suffix), args.force)
    return 0


def _v2_summary(c: replay_v2.CrossingBeamCheck) -> str:
    """What became of the logged estimates, and why the others could not be computed again."""
    line = f"{c.logged} logged, {c.identical} computed again bit for bit"
    rest = c.differ + c.uncomputed
    if not rest:
        return line
    if c.other_stations:
        stations = ", ".join(map(str, c.other_stations))
        return (f"{line}; {rest} not computable again: the log holds no angles of stations "
                f"{stations}, with which the firmware pairs stations too (findOtherBaseStation), "
                "and which pair made an estimate is not logged")
    largest = f", largest difference {c.max_err_m:.2e} m" if c.differ else ""
    return f"{line}; {c.differ} differ, {c.uncomputed} give no position{largest}"


def _run_ekf(args, log, system, dtype) -> int:
    check_system_type(log, system)
    est = replay_ekf(log, system, dtype=dtype)
    report = {"firmware": log_build(log), **compare_to_onboard(est, log)}
    if args.json:
        print_json(report)
    else:
        r = report[EKF]
        print(f"{args.log}{_built(report)}: offline EKF, {r['n']} estimates at 100 Hz; against "
              f"the logged stateEstimate ({r['onboard_kind']}): median {r['median_diff_to_onboard_m']:.2e} m, "
              f"max {r['max_diff_to_onboard_m']:.2e} m")
    if args.out:
        output.write(args.out, est.dumps(args.out.suffix), args.force)
    return 0


def _built(report: dict) -> str:
    """`` (firmware 2021)``: the build the log's header names, as the report's first line says it."""
    return f" (firmware {report['firmware']})" if report["firmware"] else " (firmware unknown)"


def _print_report(path: Path, report: dict) -> None:
    print(f"{path}{_built(report)}: replay of the onboard crossing-beam pipeline")
    ca = report.get("corrected_angle")
    if ca:
        print(f"  corrected angles  {ca['n']} events, {ca['frac_within_1e-6']:.4%} within 1e-6 rad "
              f"of the logged value, max error {ca['max_abs_err_rad']:.2e} rad")
        _print_angle_kinds(ca)
    cb = report["crossing_beam"]
    print(f"  crossing beam     {cb['replayed_count']} replayed estimates, "
          f"{cb['onboard_count']} computed onboard")
    oracle = cb.get("oracle")
    if oracle:
        print(f"  at onboard events {oracle['frac_within_1e-5']:.2%} within 1e-5 m, median error "
              f"{oracle['median_err_m']:.2e} m, max {oracle['max_err_m']:.2e} m")


def _print_angle_kinds(ca: dict) -> None:
    """Which logged angles the replay could not reproduce, and why (see angle_agreement)."""
    pairs, lone = ca["pairs"], ca["lone"]
    if pairs["n"] == pairs["reproduced"] and not lone["n"] and not ca["not_comparable"]:
        return
    line = f"    in pairs        {pairs['n']}: {pairs['reproduced']} reproduced"
    if pairs["from_earlier_sweep0"]:
        line += (f", {pairs['from_earlier_sweep0']} corrected onboard from an older sweep 0 than "
                 "the one written (not reproducible)")
    if pairs["differ"]:
        line += f", {pairs['differ']} differ"
    print(line)
    if lone["n"]:
        print(f"    lone sweeps     {lone['n']}: {lone['reproduced']} reproduced (each logs what its "
              "slot last held, shown only if that correction was written)")
    if ca["not_comparable"]:
        print(f"    not comparable  {ca['not_comparable']}: no replayed value (a lone sweep before "
              "any pair of its slot) or no logged one (NaN)")
