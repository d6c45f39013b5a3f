"""``lhlink demo``: the whole workflow against the packaged mock, no hardware, no network.

Starts the mock scene in-process, says in plain words what it simulates and what the demo
measures, starts from a room whose base stations the Crazyflie does not know (their geometry
estimated with cflib's solver while the mock's hand carries the Crazyflie, uploaded, and
compared with the scene's), records a stationary and a flight session with ``session``, then
runs ``analyze`` on them: the tables on screen, one HTML page
of tables and figures (its path printed), the figures as PNG files and the figures as JSON.
The steps are one list (:func:`steps`), each a line and a command: a step is added there.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from lhlink.protocol import output
from lhlink.protocol.firmware import DATASET_BUILD

from ..radio import air
from ..radio.install import install, uninstall
from ..estimate.constants import LH1, LH2
from ..mock.decks.lighthouse import Noise
from ..mock.scene import SCENES, Scene
from ..mock.scene import load as load_scene
from ..mock.server import MockServer
from ..device.hand import HandClient
from . import analyze, geometry, session
from .room import start_from_unknown_room
from .common import CliError

DEMO_SCENE = SCENES / "default.yaml"
"""The packaged scene, its deck as the dataset's: frames, the 2021 pulse processor, the
measured noise, the card's stalls (so the demo's figures are the real deck's kind)."""
LINK = {"timeout_s": 60, "op_timeout_s": 30}  # patient: the mock may share this process
DEMO_FIRMWARE = DATASET_BUILD  # the dataset's build: its card logs what the demo analyses
DEMO_SPEED = 3.0  # simulated seconds per wall second: the sessions wait on the Crazyflie's clock
UNFINISHED = ".lhlink-demo-unfinished"
"""Marks a folder a demo is writing or failed in: the next demo may reuse it unasked."""
OUTPUTS = ("system-config.yaml", "stationary", "flight", "plots", "results.json", "report.html")


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="record and analyse two sessions against the mock",
                       description="Run the whole workflow against the packaged mock Crazyflie: "
                                   "estimate the base stations' geometry with the mock's hand and upload it, "
                                   "record a stationary and a flight session, "
                                   "analyse them and write the figures.")
    p.add_argument("--out", type=Path, default=Path("lhlink-demo"), metavar="DIR",
                   help="where the sessions and figures go (default ./lhlink-demo)")
    p.add_argument("--force", action="store_true", help="reuse a non-empty DIR")
    p.add_argument("--radio", action="store_true",
                   help="talk to the mock over radio://0/80/2M/E7E7E7E7E7 through a virtual "
                        "Crazyradio (cflib's radio driver, polled, slower) instead of udp://")
    p.set_defaults(run=run)


def run(args) -> int:
    out = args.out
    _prepare(out, args.force)
    scene = _demo_scene()
    for line in what_it_shows(scene):
        print(line, flush=True)
    mock = _radio_mock(air.RadioAddress.parse("80/2M/E7E7E7E7E7")) if args.radio else _udp_mock()
    with mock as (uri, hand):
        print("== finding where the base stations are: the Crazyflie forgets their positions, "
              "then the mock's hand carries it through cfclient's geometry wizard (origin, x "
              "axis, floor, flight space)", flush=True)
        room = start_from_unknown_room(uri, hand, scene.system, out / "system-config.yaml",
                                       force=True, say=lambda line: print(f"  {line}", flush=True),
                                       **LINK)
        for line in room.lines():
            print(f"  {line}", flush=True)
        for what, argv in steps(uri, out):
            print(f"== {what}", flush=True)
            code = _sub(argv)
            if code:
                return code
    code = analyse(out)
    if not code:
        (out / UNFINISHED).unlink()
    return code


DECK_WORDS = {"lighthouse": "Lighthouse positioning", "usd": "micro-SD card",
              "active_marker": "active-marker", "flow2": "flow", "zranger2": "z-ranger",
              "multiranger": "multi-ranger"}


def what_it_shows(scene: Scene) -> list[str]:
    """The demo's first lines: what is simulated and what is measured, in plain words."""
    version = {LH1: "V1", LH2: "V2"}.get(scene.system.system_type, "")
    decks = [DECK_WORDS.get(d, d) for d in scene.decks]
    m = scene.mocap
    like_real = []
    if scene.pulse_processor.frames:
        like_real.append("the Lighthouse deck misses the sweeps the real one missed")
    if scene.noise == Noise.measured(scene.system.system_type):
        like_real.append("its angles are as noisy as the real one's")
    if scene.card_stalls:
        like_real.append("the SD card pauses now and then as the real card did")
    if scene.pulse_processor.frames:
        deck = "as in the paper's recordings: " + _listed(like_real)
    else:
        deck = "an ideal Lighthouse deck: every sweep a sensor sees gives an angle" + \
            "".join(f"; {part}" for part in like_real)
    return [
        "lhlink demo: the whole workflow of the paper, on a simulated Crazyflie (no hardware, "
        "no network)",
        f"  simulated: a Crazyflie with {_listed(decks)} deck{'s' if len(decks) > 1 else ''}, "
        f"{len(scene.system.geometries)} Lighthouse {version} base stations, and a "
        f"motion-capture system ({m.rate_hz:g} frames a second, {m.latency_ms:g} ms late, its "
        "own clock and axes, as a real one)",
        f"  {deck}",
        "  measured, as on real recordings: how often and how steadily the Crazyflie standing "
        "still estimates its position (Table III), and how far its estimates in flight are from "
        "the motion capture once lhlink has found the clock offset and the turn between their "
        "axes (accuracy)",
    ]


def _listed(words: list[str]) -> str:
    return ", ".join(words[:-1]) + (" and " if len(words) > 1 else "") + (words[-1] if words else "")


def steps(uri: str, out: Path) -> list[tuple[str, list[str]]]:
    """What the demo does against the mock at ``uri``, in order: a line saying it, and the
    lhlink command that does it."""
    link = ["--timeout", str(LINK["timeout_s"]), "--op-timeout", str(LINK["op_timeout_s"])]
    return [
        ("recording 10 s of the Crazyflie standing still",
         ["session", uri, "--out", str(out / "stationary"), "--duration", "10", *link]),
        ("recording a flight over the paper's sweeping pattern at 0.5 m/s",
         ["session", uri, "--out", str(out / "flight"), "--fly", "sweep",
          "--velocity", "0.5", *link]),
    ]


def analyse(out: Path) -> int:
    """The two recordings' tables on screen, and where the page, figures and numbers went."""
    print("== analysing both recordings against their motion capture", flush=True)
    report = out / "report.html"
    code = _sub(["analyze", str(out / "stationary"), str(out / "flight"), "--plots",
                 str(out / "plots"), "--json", str(out / "results.json"), "--report", str(report),
                 "--force"])
    if report.is_file():
        print(f"\n== the tables, figures and how each was obtained, on one page: {report} "
              f"(open it in a browser); the figures also in {out / 'plots'}, the numbers in "
              f"{out / 'results.json'}", flush=True)
    return code


def _prepare(out: Path, force: bool) -> None:
    """An empty or new ``out``, marked unfinished until the demo ends well. A folder an earlier
    demo left unfinished is reused unasked (its outputs removed); any other non-empty folder
    only with ``--force``, added to."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise CliError(f"{out} is not a folder; choose --out")
    if out.exists() and any(out.iterdir()):
        if (out / UNFINISHED).is_file():
            print(f"== reusing {out}, which an earlier demo left unfinished", flush=True)
            for name in OUTPUTS:
                path = out / name
                if path.is_symlink() or path.is_file():
                    path.unlink()
                elif path.is_dir():
                    shutil.rmtree(path)
        elif not force:
            raise CliError(f"{out} is not empty; pass --force to add to it, or choose --out")
    output.write(out / UNFINISHED, b"", force=True)  # never through a symlink


def _demo_scene():
    return replace(load_scene(DEMO_SCENE), firmware=DEMO_FIRMWARE)


@contextmanager
def _udp_mock():
    with MockServer(_demo_scene(), port=0, speed=DEMO_SPEED) as mock:
        yield mock.uri, mock  # in this process the mock is its own hand


@contextmanager
def _radio_mock(radio: air.RadioAddress):
    """The mock in a process of its own, heard through a virtual Crazyradio in this one: in one
    interpreter the simulation would keep the radio's round trips waiting for its lock."""
    with tempfile.TemporaryDirectory(prefix="lhlink-demo-") as tmp:
        os.environ[air.AIR_ENV] = str(Path(tmp) / "air")  # heard by nobody else
        process = subprocess.Popen(
            [sys.executable, "-m", "lhlink.cli.main", "mock", "--port", "0", "--radio", str(radio),
             "--control", "0", "--scene", str(DEMO_SCENE), "--firmware", DEMO_FIRMWARE,
             "--speed", str(DEMO_SPEED), "--card", str(Path(tmp) / "card")],
            stdout=subprocess.PIPE, text=True)
        try:
            ready = process.stdout.readline()  # printed once the mock listens
            hand_line = process.stdout.readline()  # "  hand on tcp://127.0.0.1:PORT ..."
            if not ready.startswith("mock Crazyflie") or "tcp://" not in hand_line:
                raise CliError(f"the demo's mock did not start (exit {process.wait()})")
            port = int(hand_line.split("tcp://", 1)[1].split()[0].rsplit(":", 1)[1])
            install(1)
            hand = HandClient("127.0.0.1", port)
            try:
                yield radio.uri(), hand
            finally:
                hand.close()
        finally:
            uninstall()
            process.terminate()
            process.wait()


def _sub(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lhlink")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (geometry, session, analyze):
        module.add_parser(sub)
    args = parser.parse_args(argv)
    code = args.run(args) or 0
    if code:
        print(f"lhlink demo: step '{' '.join(argv[:2])}' exited {code}", file=sys.stderr)
    return code
