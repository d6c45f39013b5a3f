"""``lhlink demo``: the whole workflow against the packaged mock, no hardware, no network.

Starts the mock scene in-process, uploads its geometry with ``geometry
upload``, records a stationary and a flight session with ``session``, then
runs ``analyze`` on them: the tables on screen, the figures as PNG files.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

from lhlink.protocol import output

from ..radio import air
from ..radio.install import install, uninstall
from ..mock.scene import SCENES
from ..mock.scene import load as load_scene
from ..mock.server import MockServer
from . import analyze, geometry, session
from .common import CliError

DEMO_SCENE = SCENES / "default.yaml"
"""The packaged scene, its deck as the dataset's: frames, the 2021 pulse processor, the
measured noise, the card's stalls (so the demo's figures are the real deck's kind)."""
DEMO_SPEED = 3.0  # simulated seconds per wall second: the sessions wait on the Crazyflie's clock
UNFINISHED = ".lhlink-demo-unfinished"
"""Marks a folder a demo is writing or failed in: the next demo may reuse it unasked."""
OUTPUTS = ("stationary", "flight", "plots", "results.json")


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="record and analyse two sessions against the mock",
                       description="Run the whole workflow against the packaged mock Crazyflie: "
                                   "upload geometry, record a stationary and a flight session, "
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
    mock = _radio_mock(air.RadioAddress.parse("80/2M/E7E7E7E7E7")) if args.radio else _udp_mock()
    print(f"== the mock: {load_scene(DEMO_SCENE).deck_model()}", flush=True)
    with mock as uri:
        link = ["--timeout", "60", "--op-timeout", "30"]  # patient: the mock shares this process
        steps = [
            ("uploading the mock's base-station geometry",
             ["geometry", "upload", uri, str(SCENES / "default-system-config.yaml"), *link]),
            ("recording 10 s stationary",
             ["session", uri, "--out", str(out / "stationary"), "--duration", "10", *link]),
            ("recording a flight over the paper's sweeping pattern at 0.5 m/s",
             ["session", uri, "--out", str(out / "flight"), "--fly", "sweep",
              "--velocity", "0.5", *link]),
        ]
        for what, argv in steps:
            print(f"== {what}", flush=True)
            code = _sub(argv)
            if code:
                return code
    print("== analysing", flush=True)
    code = _sub(["analyze", str(out / "stationary"), str(out / "flight"), "--plots",
                 str(out / "plots"), "--json", str(out / "results.json"), "--force"])
    if not code:
        (out / UNFINISHED).unlink()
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


@contextmanager
def _udp_mock():
    with MockServer(load_scene(DEMO_SCENE), port=0, speed=DEMO_SPEED) as mock:
        yield mock.uri


@contextmanager
def _radio_mock(radio: air.RadioAddress):
    """The mock in a process of its own, heard through a virtual Crazyradio in this one: in one
    interpreter the simulation would keep the radio's round trips waiting for its lock."""
    with tempfile.TemporaryDirectory(prefix="lhlink-demo-") as tmp:
        os.environ[air.AIR_ENV] = str(Path(tmp) / "air")  # heard by nobody else
        process = subprocess.Popen(
            [sys.executable, "-m", "lhlink.cli.main", "mock", "--port", "0", "--radio", str(radio),
             "--scene", str(DEMO_SCENE),
             "--speed", str(DEMO_SPEED), "--card", str(Path(tmp) / "card")],
            stdout=subprocess.PIPE, text=True)
        try:
            ready = process.stdout.readline()  # printed once the mock listens
            if not ready.startswith("mock Crazyflie"):
                raise CliError(f"the demo's mock did not start (exit {process.wait()})")
            install(1)
            yield radio.uri()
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
