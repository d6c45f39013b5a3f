"""Digests of what the mock's deterministic runs write: run it on two checkouts to see that a
change to the mock's speed left its results alone, byte for byte.

Each scenario drives a :class:`~lhlink.mock.crazyflie.SimCrazyflie` straight (no sockets, no
wall clock), with its scene's seed, and digests what it leaves: the uSD log, the motion
capture's recording and every packet it sent (log blocks, console). Scenarios: the packaged
scene standing and recording (``lighthouse.method`` 1 and 0; ideal sweeps), flying a
high-level take-off, go-to and landing with a 10 Hz log block, a hand-held sweep, an LH1
room at the frame level.

    python bench/mock_digest.py            # this checkout
    python bench/mock_digest.py --firmware 2021
    PYTHONPATH=/path/to/other/checkout python bench/mock_digest.py
"""
from __future__ import annotations

import argparse
import hashlib
import struct
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from lhlink.estimate import registry  # noqa: E402
from lhlink.mock.crazyflie import SimCrazyflie  # noqa: E402
from lhlink.mock.scene import DEFAULT_SCENE, SCENES, hand_held, load, standing  # noqa: E402
from lhlink.protocol.crtp import HighLevel, Log, Packet, Port  # noqa: E402

LOG_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stabilizer.roll",
            "stabilizer.pitch", "stabilizer.yaw")
"""What the flying scenario's 10 Hz log block reads, as a client logging a flight would."""


def log_block(cf: SimCrazyflie, block_id: int = 1, period_10ms: int = 10) -> None:
    """A log block of :data:`LOG_VARS` created and started through the log port, as cflib does."""
    spec = b"".join(bytes([Log.TYPES["float"]]) + struct.pack("<H", cf.logvars.index_of(n))
                    for n in LOG_VARS)
    cf.handle(Packet(Port.LOGGING, Log.SETTINGS, bytes([Log.CREATE_BLOCK_V2, block_id]) + spec))
    cf.handle(Packet(Port.LOGGING, Log.SETTINGS, bytes([Log.START, block_id, period_10ms])))


def high_level(cf: SimCrazyflie, fmt: str, *values) -> None:
    cf.handle(Packet(Port.SETPOINT_HL, 0, struct.pack(fmt, *values)))


def run(cf: SimCrazyflie, seconds: float, sent: list, every: float = 0.002) -> None:
    """``seconds`` of simulated time in the service loop's slices, keeping what it sent."""
    end = cf.t + seconds
    while cf.t < end - 1e-9:
        cf.advance(min(end, cf.t + every))
        sent.extend(pk.to_bytes() for pk in cf.outbox)
        cf.outbox.clear()


def recording(scene, folder: Path, seconds: float, method: int = 1, fly: bool = False,
              block: bool = False) -> dict:
    """A recording as a session makes it: logging, LEDs lit for ``seconds`` (flying a take-off,
    a go-to and a landing within them with ``fly``), LEDs off, logging off."""
    (folder / "card").mkdir(parents=True)
    (folder / "card" / "config.txt").write_bytes((SCENES / "config.txt").read_bytes())
    cf = SimCrazyflie(scene, folder / "card", build=BUILD)
    sent: list = []
    cf.set_param("lighthouse.method", method)
    if block:
        log_block(cf)
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    run(cf, 0.5, sent)
    cf.set_param("activeMarker.mode", 1)
    if fly:
        high_level(cf, "<BBff?f", HighLevel.TAKEOFF_2, 0, 0.5, 0.0, False, 1.5)
        run(cf, 2.0, sent)
        high_level(cf, "<BBBBfffff", HighLevel.GO_TO_2, 0, 1, 0, 0.6, 0.3, 0.0, 0.0, 2.0)
        run(cf, 2.5, sent)
        high_level(cf, "<BBff?f", HighLevel.LAND_2, 0, 0.0, 0.0, False, 1.5)
        run(cf, max(0.0, seconds - 4.5), sent)
    else:
        run(cf, seconds, sent)
    cf.set_param("activeMarker.mode", 0)
    run(cf, 0.5, sent)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    digest = hashlib.sha256
    return {"log": digest(cf.usd.last_closed).hexdigest()[:16],
            "mocap": digest(cf.mocap_memory.data or b"").hexdigest()[:16],
            "packets": digest(b"".join(sent)).hexdigest()[:16],
            "estimate": digest(np.asarray(cf.estimate, float).tobytes()).hexdigest()[:16]}


def scenarios() -> dict:
    sys.path.insert(0, str(ROOT / "tests"))
    from support import make_config  # the tests' two-station rooms (known truth)
    def base():  # anew each time: a flown scene's body is the world's, kept across Crazyflies
        return load(DEFAULT_SCENE)
    return {
        "standing, method 1": lambda d: recording(base(), d, 3.0),
        "standing, method 0": lambda d: recording(base(), d, 3.0, method=0),
        "standing, ideal sweeps": lambda d: recording(
            replace(base(), pulse_processor=registry.pulse_processor("ideal", 2)), d, 3.0),
        "flying, 10 Hz log block": lambda d: recording(base(), d, 7.0, fly=True, block=True),
        "hand-held sweep": lambda d: recording(
            hand_held(base().system, [0.0, 0.0, 1.0], [0.5, 0.5, 0.3]), d, 3.0),
        "LH1 standing, frames": lambda d: recording(
            standing(make_config(1), [0.1, 0.2, 0.0], 20.0), d, 3.0, method=0),
    }


BUILD: str | None = None  # the firmware build every scenario runs (None: its scene's)


def main(argv=None) -> int:
    from lhlink.protocol.firmware import BUILDS  # (here: bench/swarm_scale.py drives older checkouts)
    global BUILD
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run the scenarios whose name contains this")
    parser.add_argument("--firmware", choices=BUILDS,
                        help="the build every scenario runs (default: each scene's)")
    args = parser.parse_args(argv)
    BUILD = args.firmware
    with tempfile.TemporaryDirectory(prefix="lhlink-digest-") as tmp:
        for k, (name, scenario) in enumerate(scenarios().items()):
            if args.only and args.only not in name:
                continue
            result = scenario(Path(tmp) / str(k))
            print(f"{name:26s} " + " ".join(f"{key}={value}" for key, value in result.items()),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
