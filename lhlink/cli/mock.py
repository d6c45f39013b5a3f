"""``lhlink mock``: run a simulated Crazyflie that cflib and lhlink connect to over UDP."""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from lhlink.protocol.firmware import BUILDS, DATASET_BUILD, FIRMWARE_RELEASE

from ..estimate import registry
from ..mock.decks import CATALOG
from ..radio import air, install
from ..mock.scene import DEFAULT_SCENE, checked_decks, load
from ..mock.server import BASE_PORT, LinkSettings, MockServer
from ..mock.swarm import SPACING_M, Swarm

def add_parser(sub) -> None:
    p = sub.add_parser("mock", help="run a simulated Crazyflie on udp://127.0.0.1:PORT (and radio)",
                       description="Run a simulated Crazyflie with Lighthouse, uSD-card and "
                                   "active-marker decks until interrupted; point cflib or "
                                   "lhlink at the URI it prints. With --radio it also listens "
                                   "on a radio channel and address, which virtual Crazyradios "
                                   "reach; with -- COMMAND it runs COMMAND with virtual "
                                   "Crazyradios installed in its Python, serves until COMMAND "
                                   "exits, and exits with its status.")
    p.add_argument("--port", type=int, default=BASE_PORT, help=f"UDP port (default {BASE_PORT})")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--scene", type=Path,
                        help="scene YAML, or a packaged scene's name (default, four-stations: the "
                             "four-station room); default: the packaged scene")
    source.add_argument("--replay", type=Path, metavar="LOG",
                        help="play a recorded log's raw Lighthouse angles instead of simulating")
    p.add_argument("--decks", metavar="LIST",
                   help="comma-separated decks to carry instead of the scene's (of "
                        f"{', '.join(CATALOG)}); 'none' for a bare Crazyflie")
    p.add_argument("--config", type=Path, metavar="SYSTEM_CONFIG",
                   help="with --replay: the recording's system-config.yaml")
    p.add_argument("--card", type=Path, metavar="DIR",
                   help="folder standing in for the uSD card (default: a temporary one)")
    p.add_argument("--state", type=Path, metavar="DIR",
                   help="the Crazyflie's storage (persistent parameters, flashed geometry, radio "
                        "config); default DIR.state beside --card, none for a temporary card")
    p.add_argument("--rate", type=float, metavar="PKT_PER_S", help="cap on packets sent per second")
    p.add_argument("--latency-ms", type=float, default=0.0, help="link latency each way")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="probability of losing a memory-read reply")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scene's)")
    p.add_argument("--firmware", choices=BUILDS, metavar="|".join(BUILDS),
                   help=f"the firmware build it runs: {FIRMWARE_RELEASE}, as a Crazyflie bought "
                        f"today, or {DATASET_BUILD}, the dataset's (its card logs lhAngle, "
                        "lhUartFrame and lhCrossingBeam); it decides the triggers the card links, "
                        "the Lighthouse path and the version the Crazyflie reports (default: the "
                        f"scene's firmware, else {FIRMWARE_RELEASE})")
    names = registry.PULSE_PROCESSOR_NAMES
    p.add_argument("--pulse-processor", choices=names, metavar="|".join(names),
                   help="simulate the deck's FPGA frames (logged as lhUartFrame when the card "
                        "asks) and run this pulse processor on them (firmware: the dataset "
                        "firmware's, with its crossing-beam trigger; a scene's default; the only "
                        "one for LH1), or 'ideal': every sweep a sensor sees becomes an angle")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--control", type=int, nargs="?", const=-1, metavar="PORT",
                   help="serve the hand on loopback TCP PORT (default: the UDP port's number): "
                        "another process places, carries, tilts or puts down the body while a "
                        "client holds the link (docs/mock.md, 'The hand')")
    p.add_argument("--swarm", type=int, default=1, metavar="N",
                   help="N Crazyflies in one room, at consecutive UDP ports and radio addresses, "
                        f"{SPACING_M} m apart along x (--spacing), cards CARD/cf0 ... (default 1)")
    p.add_argument("--processes", type=int, default=1, metavar="K",
                   help="spread a --swarm over K processes, to use the machine's cores (one room "
                        "and one clock still: the same recordings however it is split; default 1)")
    p.add_argument("--spacing", type=float, default=SPACING_M, metavar="M",
                   help=f"a swarm's distance between neighbours at the start (default {SPACING_M})")
    radio = p.add_argument_group("radio")
    radio.add_argument("--radio", type=_radio_address, metavar="CH/RATE/ADDR",
                       help="also listen on this radio channel, data rate and address, as in "
                            "radio://0/CH/RATE/ADDR (e.g. 80/2M/E7E7E7E7E7)")
    radio.add_argument("--air-rtt-ms", type=float, default=air.DEFAULT_RTT_MS, metavar="MS",
                       help=f"each radio attempt's round trip (default {air.DEFAULT_RTT_MS}, a "
                            "Crazyradio PA on USB full speed)")
    radio.add_argument("--air-loss", type=float, default=0.0, metavar="P",
                       help="probability of losing a radio attempt each way (default 0)")
    radio.add_argument("--serial", metavar="NAME",
                       help="also present the Crazyflie's UART as a virtual serial port NAME, for "
                            "cflib's serial://NAME (listed to Pythons with the hook)")
    radio.add_argument("--dongles", type=int, default=1, metavar="N",
                       help="virtual Crazyradios for COMMAND (default 1)")
    radio.add_argument("--hook", action="store_true",
                       help="print the environment that gives any Python virtual Crazyradios "
                            "(for a shell's export) and exit")
    p.add_argument("child", nargs=argparse.REMAINDER, metavar="-- COMMAND",
                   help="run COMMAND with virtual Crazyradios, serving until it exits")
    p.set_defaults(run=run)


def _radio_address(text: str) -> air.RadioAddress:
    try:
        return air.RadioAddress.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def run(args) -> int:
    from .common import CliError
    # Ctrl-C (SIGINT) stops the mock even when it was started in the background by a script,
    # which starts it with SIGINT ignored: `kill -INT` is how such a script ends it
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.hook:
        for name, value in install.environment(args.dongles).items():
            print(f"{name}={value}")
        return 0
    command = args.child[1:] if args.child[:1] == ["--"] else args.child
    if not 0 <= args.air_loss < 1:
        raise CliError(f"--air-loss {args.air_loss}: a probability below 1")
    if not 0 <= args.port <= 65535:
        raise CliError(f"--port {args.port}: a UDP port is 0-65535")
    if not 0 <= args.loss < 1:
        raise CliError(f"--loss {args.loss}: a probability below 1")
    if args.rate is not None and not args.rate > 0:
        raise CliError(f"--rate {args.rate}: packets per second above 0")
    if not 0 <= args.latency_ms < 10_000:
        raise CliError(f"--latency-ms {args.latency_ms}: 0 or more (and below 10 s)")
    if not 0 <= args.speed < 1000:
        raise CliError(f"--speed {args.speed}: 0 or more (and below 1000)")
    scene = load(args.scene or DEFAULT_SCENE)
    if args.seed is not None:
        scene.seed = args.seed
    if args.firmware is not None:
        scene.firmware = args.firmware
    elif args.replay:  # it plays a log's lhAngle cycles: the dataset build's pipeline and card
        scene.firmware = DATASET_BUILD
    if args.pulse_processor is not None:
        scene.pulse_processor = registry.pulse_processor(args.pulse_processor,
                                                         scene.system.system_type)
    if args.decks is not None:
        names = [] if args.decks == "none" else [d.strip() for d in args.decks.split(",") if d.strip()]
        try:
            scene.decks = checked_decks(names)
        except ValueError as e:
            raise CliError(f"--decks: {e}") from None
    if args.replay and not args.config:
        raise CliError("--replay needs --config SYSTEM_CONFIG")
    if args.swarm < 1:
        raise CliError(f"--swarm {args.swarm}: at least 1")
    if args.swarm > 1 and (args.serial or args.replay or args.state or args.control is not None):
        raise CliError("--serial, --replay, --state and --control are for one Crazyflie, not a "
                       "--swarm")
    if args.control is not None and not -1 <= args.control <= 65535:
        raise CliError(f"--control {args.control}: a TCP port is 0-65535")
    if not 1 <= args.processes <= args.swarm:
        raise CliError(f"--processes {args.processes}: 1 to the --swarm's {args.swarm}")
    link = LinkSettings(args.rate, args.latency_ms, args.loss, seed=scene.seed)
    conditions = air.AirConditions(args.air_rtt_ms, args.air_loss, args.air_loss)
    if args.swarm > 1:
        served = Swarm(args.swarm, scene, args.card, args.port, args.radio, args.spacing,
                       processes=args.processes, host=args.host, link=link, speed=args.speed,
                       conditions=conditions)
    else:
        control = args.control
        if control == -1:  # the UDP port's number, over TCP (0: a free one, told below)
            control = args.port
        served = MockServer(scene, args.card, args.port, args.host, link, args.speed, args.state,
                            args.radio, conditions, serial=args.serial, control=control)
        if args.replay:
            from ..mock.playback import attach_replay
            try:
                attach_replay(served.cf, args.replay, args.config)
            except BaseException:  # a log or config it cannot play: nothing left behind
                served.__exit__(None, None, None)
                raise
    try:
        served.__enter__()
    except OSError as e:
        raise CliError(f"cannot listen on {args.host}:{args.port}: {e.strerror}") from None
    except RuntimeError as e:  # a swarm's process that did not start
        raise CliError(str(e)) from None
    if not command:
        if args.swarm > 1:
            places = [([m.uri] + ([m.radio_uri] if m.radio_uri else []), m.card)
                      for m in served.members]
        else:
            places = [([served.uri] + ([served.radio_uri] if served.radio else [])
                       + ([f"serial://{args.serial} ({served.uart.device})"] if served.uart else []),
                       served.card)]
        for where, card in places:
            print(f"mock Crazyflie on {', '.join(where)} (card {card}); Ctrl-C to stop", flush=True)
        if args.swarm > 1 and args.processes > 1:
            print(f"  the swarm in {args.processes} processes, one room and one clock", flush=True)
        if args.swarm == 1 and served.control is not None:
            print(f"  hand on tcp://127.0.0.1:{served.control.port} (lhlink.protocol.hand)",
                  flush=True)
        if "lighthouse" in scene.decks:
            print(f"  {scene.deck_model()}", flush=True)
        else:
            print(f"  firmware {scene.firmware}", flush=True)
    try:
        if not command:
            # serve until interrupted, or until a thread (a swarm's process) fails
            alive = served.alive if args.swarm > 1 else \
                lambda: all(thread.is_alive() for thread in served._threads)
            while alive():
                # not join(): a Ctrl-C inside Thread.join can leave the thread's state wrong for
                # the shutdown that follows (CPython 3.9-3.11, python/cpython#90882)
                time.sleep(0.5)
            print("lhlink mock: the mock's server thread stopped (its traceback is above)",
                  file=sys.stderr)
            return 1
        env = dict(os.environ, **install.environment(args.dongles))
        try:
            return subprocess.call(command, env=env)
        except OSError as e:
            raise CliError(f"{command[0]}: {e.strerror}") from None
    finally:
        served.__exit__(None, None, None)
