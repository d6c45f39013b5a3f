"""The mock's CPU time per simulated second: the packaged two-station scene against the
four-station room, at each level of the Lighthouse deck's simulation.

Each case is a :class:`~lhlink.mock.crazyflie.SimCrazyflie` stepped directly, as the tests'
``support.step`` does (no server, no link, no wall clock): a second to boot and settle, then
``--span`` simulated seconds timed with ``time.process_time`` (this process's CPU: other load
on the machine adds noise, not its own time), best of ``--repeat``. The Crazyflie runs the
firmware's default method (the EKF, ``lighthouse.method`` 1) and records to its card with the
packaged ``config.txt``, as during a session. Levels: ``ideal`` (every sweep a sensor sees
becomes an angle) and ``firmware`` (the FPGA's frames through the firmware's pulse processor);
motions: standing on the floor, as the packaged scenes start, and swept by hand (every sweep
simulated at moving sensors). The ratio is the four-station figure over the two-station one of
the same build, level and motion, measured in the same run.

``--firmware 2021,2026.08`` measures each named build, passed to the mock as a scene's
``firmware:`` key; a mock without that key (no build switch yet) refuses it, in one line, and
without the option the figures are of the mock's one build.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _common import results

from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import SCENES, Scene, SceneError, load
from support import step

SCENES_COMPARED = (("2 stations", "default"), ("4 stations", "four-stations"))
LEVELS = ("ideal", "firmware")
MOTIONS = (("standing", None),
           ("hand-held", {"kind": "sweep", "center": [0.0, 0.0, 1.0], "amplitude": [0.8, 0.8, 0.4]}))
SETTLE_S = 1.0
SLICE_S = 0.05  # what a test's step and the server advance at a time


def case(base: str, level: str, motion: dict | None, build: str | None) -> Scene:
    """The packaged scene ``base`` with this level, motion and build, each set as a scene file
    sets it (so a build is named as a user names it, through the scene's own checks)."""
    over: dict = {"pulse_processor": level}
    over.update({"motion": motion} if motion else {})
    over.update({"firmware": build} if build else {})
    return load(base, over)


def cpu_per_simulated_s(scene: Scene, span_s: float, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="lhlink-bench-card-") as card:
            shutil.copy(SCENES / "config.txt", card)
            cf = SimCrazyflie(scene, Path(card))
            cf.usd.set_logging(1, cf.cf_us(cf.t))
            step(cf, SETTLE_S, SLICE_S)
            start = time.process_time()
            step(cf, span_s, SLICE_S)
            best = min(best, (time.process_time() - start) / span_s)
            cf.usd.set_logging(0, cf.cf_us(cf.t))
    return best


def measure(builds: list[str | None], span_s: float, repeat: int) -> None:
    for build in builds:
        try:
            case(SCENES_COMPARED[0][1], LEVELS[0], None, build)
        except SceneError as e:
            sys.exit(f"bench/mock_cpu.py: --firmware {build}: the mock takes no such build ({e})")
    print(f"the mock's CPU s per simulated s (best of {repeat}, {span_s:g} s each after "
          f"{SETTLE_S:g} s; EKF, card recording)")
    for build in builds:
        print(f"build: {build or 'the mock as it is (no --firmware)'}")
        print(f"  {'level':<10}{'motion':<11}" +
              "".join(f"{name:>12}" for name, _ in SCENES_COMPARED) + f"{'ratio':>8}")
        for level in LEVELS:
            for motion, spec in MOTIONS:
                cpu = [cpu_per_simulated_s(case(base, level, spec, build), span_s, repeat)
                       for _, base in SCENES_COMPARED]
                print(f"  {level:<10}{motion:<11}" + "".join(f"{c:>12.3f}" for c in cpu) +
                      f"{cpu[1] / cpu[0]:>8.2f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--firmware", metavar="BUILD[,BUILD]",
                        help="the builds to measure (a scene's firmware key), e.g. 2021,2026.08")
    parser.add_argument("--span", type=float, default=10.0, metavar="S",
                        help="simulated seconds timed per case (default 10)")
    parser.add_argument("--repeat", type=int, default=3, metavar="N", help="best of N (default 3)")
    parser.add_argument("--write-results", action="store_true",
                        help="also write the figures into docs/results.md")
    args = parser.parse_args()
    if not args.span > 0 or args.repeat < 1:
        parser.error("--span above 0, --repeat at least 1")
    builds = [b.strip() for b in args.firmware.split(",") if b.strip()] if args.firmware else [None]
    with results("mock-cpu"):
        measure(builds, args.span, args.repeat)


if __name__ == "__main__":
    main()
