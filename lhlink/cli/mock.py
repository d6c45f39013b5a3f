"""``lhlink mock``: run a simulated Crazyflie that cflib and lhlink connect to over UDP."""
from __future__ import annotations

import threading
from pathlib import Path

from ..mock.decks import CATALOG
from ..mock.scene import DEFAULT_SCENE, checked_decks, load
from ..mock.server import BASE_PORT, LinkSettings, MockServer


def add_parser(sub) -> None:
    p = sub.add_parser("mock", help="run a simulated Crazyflie on udp://127.0.0.1:PORT",
                       description="Run a simulated Crazyflie with Lighthouse, uSD-card and "
                                   "active-marker decks until interrupted; point cflib or "
                                   "lhlink at the URI it prints.")
    p.add_argument("--port", type=int, default=BASE_PORT, help=f"UDP port (default {BASE_PORT})")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--scene", type=Path, help="scene YAML (default: the packaged scene)")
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
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.set_defaults(run=run)


def run(args) -> int:
    from .common import CliError
    scene = load(args.scene or DEFAULT_SCENE)
    if args.seed is not None:
        scene.seed = args.seed
    if args.decks is not None:
        names = [] if args.decks == "none" else [d.strip() for d in args.decks.split(",") if d.strip()]
        try:
            scene.decks = checked_decks(names)
        except ValueError as e:
            raise CliError(f"--decks: {e}") from None
    if args.replay and not args.config:
        raise CliError("--replay needs --config SYSTEM_CONFIG")
    link = LinkSettings(args.rate, args.latency_ms, args.loss, seed=scene.seed)
    server = MockServer(scene, args.card, args.port, args.host, link, args.speed, args.state)
    if args.replay:
        from ..mock.playback import attach_replay
        attach_replay(server.cf, args.replay, args.config)
    try:
        server.start()
    except OSError as e:
        raise CliError(f"cannot listen on {args.host}:{args.port}: {e.strerror}") from None
    print(f"mock Crazyflie on {server.uri} (card {server.card}); Ctrl-C to stop", flush=True)
    try:
        threading.Event().wait()
    finally:
        server.stop()
    return 0
