"""``lhlink session URI... --out DIR``: record one experiment the way the paper did, on one
Crazyflie or a swarm."""
from __future__ import annotations

import math
import signal
import sys
import threading
from pathlib import Path

from ..device.session import PATTERNS, SessionOptions, check_writable, load_flight, run_session
from ..device.swarm import run_swarm
from ..protocol import swarm as swarm_file
from ..protocol.swarm import Member
from ..protocol.firmware import CROSSING_BEAM, LIGHTHOUSE_METHODS
from .common import CliError, add_link_options, byte_progress, open_device, say


def add_parser(sub) -> None:
    p = sub.add_parser("session", help="record an experiment: LEDs, logging, flight, download",
                       description="Check the Crazyflie, start uSD logging, switch the "
                                   "active-marker LEDs on, record or fly, switch them off, stop "
                                   "logging and download the log (and the mock's motion "
                                   "capture) into DIR. Ctrl-C ends the recording cleanly.")
    p.add_argument("uri", nargs="*", help="one Crazyflie, or several recorded together (a swarm, "
                   "in DIR/cf0, DIR/cf1, ...; each flight shifted by --spacing along x)")
    p.add_argument("--swarm", type=Path, metavar="FILE",
                   help="a swarm file instead of URIs: NAME URI [DX DY DZ] per line")
    p.add_argument("--spacing", type=float, default=0.5, metavar="M",
                   help="a swarm's flight offsets along x, centred (default 0.5, as lhlink mock "
                        "--swarm places its Crazyflies)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--duration", type=float, metavar="S",
                   help="seconds to record (default 10, or the whole pattern when flying)")
    p.add_argument("--method", choices=sorted(LIGHTHOUSE_METHODS), default=CROSSING_BEAM)
    p.add_argument("--fly", metavar="PATTERN|FILE.py",
                   help="fly while recording: the pattern sweep or random (high-level commander), "
                        "or the fly(cf) function of a Python file (any cflib flight, such as a "
                        "MotionCommander script)")
    p.add_argument("--velocity", type=float, default=0.25, metavar="V", help="m/s (default 0.25)")
    p.add_argument("--mocap", choices=["auto", "none"], default="auto",
                   help="auto: also save the mock's simulated motion capture")
    p.add_argument("--box", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   default=(-0.6, -0.6, 0.5, 0.6, 0.6, 1.4), help="flight volume corners, m")
    add_link_options(p)
    p.set_defaults(run=run)


class _RecordingBar:
    """Seconds recorded, on the Crazyflie's clock (silent when stderr is not a terminal)."""

    def __init__(self, duration_s):
        self.duration_s = duration_s
        self.bar = None
        self.first = None

    def update(self, t_ms: float) -> None:
        if self.bar is None:  # made on the first sample, so it follows the "recording" line
            from tqdm import tqdm
            total = self.duration_s
            self.bar = tqdm(total=total, desc="recording", unit="s", leave=False,
                            bar_format="{desc}: {n:.1f}/{total} s" if total else "{desc}: {n:.1f} s",
                            disable=not sys.stderr.isatty())
            self.first = t_ms
        self.bar.n = (t_ms - self.first) / 1000
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def flight_of(fly: str | None):
    if fly is None or fly in PATTERNS:
        return fly
    if not fly.endswith(".py"):
        raise CliError(f"--fly {fly}: neither a pattern ({', '.join(PATTERNS)}) nor a Python file")
    return load_flight(fly)


def options_from(args) -> SessionOptions:
    return SessionOptions(out=args.out, duration_s=args.duration, method=args.method,
                          fly=flight_of(args.fly),
                          velocity_m_s=args.velocity, mocap=args.mocap,
                          box=(tuple(args.box[:3]), tuple(args.box[3:])))


def members_from(args) -> list[Member]:
    if args.swarm and args.uri:
        raise CliError("give URIs or --swarm FILE, not both")
    if args.swarm:
        return swarm_file.load(args.swarm)
    if not args.uri:
        raise CliError("give the Crazyflie's URI (or several, or --swarm FILE)")
    if len(set(args.uri)) < len(args.uri):
        raise CliError("a URI is listed twice")
    offsets = swarm_file.row(len(args.uri), args.spacing)
    return [Member(f"cf{k}", uri, offset) for k, (uri, offset) in enumerate(zip(args.uri, offsets))]


def _check_numbers(args) -> None:
    if args.duration is not None and not 0 < args.duration < 1e6:
        raise CliError(f"--duration {args.duration}: seconds above 0")
    if not 0 < args.velocity <= 5:
        raise CliError(f"--velocity {args.velocity}: m/s above 0 (and at most 5)")
    if not all(math.isfinite(v) for v in args.box) or \
            not all(lo < hi for lo, hi in zip(args.box[:3], args.box[3:])):
        raise CliError("--box: X0 Y0 Z0 below X1 Y1 Z1, finite")


def run(args) -> int:
    _check_numbers(args)
    options = options_from(args)  # a bad flight script is refused before connecting
    members = members_from(args)
    check_writable(args.out)
    stop, abort = threading.Event(), threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: _interrupted(stop, abort))
    clock = _RecordingBar(args.duration)
    try:
        if args.swarm or len(members) > 1:
            positions = {m.name: k for k, m in enumerate(members)}
            records = run_swarm(members, lambda uri: open_device(args, uri), options, stop, say,
                                lambda name: byte_progress(f"{name} downloading", positions[name]),
                                clock.update, abort)
        else:
            with open_device(args, members[0].uri) as device:
                records = {"": run_session(device, options, stop, say,
                                           byte_progress("downloading"), clock.update,
                                           abort=abort)}
    finally:
        signal.signal(signal.SIGINT, previous)
        clock.close()
    left = False
    for name, record in records.items():
        folder = args.out / name if name else args.out
        files = ", ".join(f"{f} ({info['bytes']} bytes)" for f, info in record["files"].items())
        print(f"{folder}: {files or 'nothing downloaded'}"
              + (" (interrupted)" if record.get("interrupted") else ""))
        if record.get("left_on_card"):
            left = True
            target = folder / record["left_on_card"]
            say(f"{record['uri']}: the log is still on the card (logging and LEDs off); fetch it "
                f"with: lhlink download {record['uri']} -o {target} --resume")
    return 130 if left else 0


def _interrupted(stop: threading.Event, abort: threading.Event) -> None:
    """Ctrl-C: the first ends the recording cleanly (and downloads), the second skips the
    download (the Crazyflie is still left safe), leaving the log on the card."""
    if not stop.is_set():
        say("stopping... (Ctrl-C again to skip the download, leaving the log on the card)")
        stop.set()
    elif not abort.is_set():
        say("stopping at once: the log stays on the card")
        abort.set()
