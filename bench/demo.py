"""What ``lhlink demo`` reports, run after run, with the packaged scene's deck and with ideal sweeps.

The demo (the quick start's main job) records a 10 s stationary session and a
flight over the paper's sweeping pattern against the packaged mock, whose deck
works as the dataset's did (the FPGA's frames through the 2021 pulse
processor, the measured sweep noise, the card's stalls), and analyses them.
The mock runs on the wall clock (3x), so the figures move from run to run: the
packaged scene runs ``--runs`` times (default 3) and the ranges of what it
printed are given, with one run's output in full; then once with
``pulse_processor: ideal`` (every sweep a sensor sees becomes an angle), the
baseline the frame-level deck replaces. The ranges are what the README quotes.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

from _common import results

from lhlink.cli import demo
from lhlink.errors import LhlinkError
from lhlink.mock.scene import SCENES


def run_demo(scene: Path, out: Path) -> tuple[float, str, dict]:
    """The demo with ``scene`` as the mock's: its wall time (s), what it printed, its
    results.json."""
    packaged, demo.DEMO_SCENE = demo.DEMO_SCENE, scene
    printed = io.StringIO()
    start = time.monotonic()
    try:
        with contextlib.redirect_stdout(printed):
            code = demo.run(argparse.Namespace(out=out, force=False, radio=False))
    except LhlinkError as e:
        raise SystemExit(f"lhlink demo with {scene.name}: {e}") from None
    finally:
        demo.DEMO_SCENE = packaged
    seconds = time.monotonic() - start
    if code:
        raise SystemExit(f"lhlink demo exited {code}:\n{printed.getvalue()}")
    return seconds, printed.getvalue(), json.loads((out / "results.json").read_text())


def figures(seconds: float, document: dict) -> dict:
    """The figures the demo prints: its time, the standing Crazyflie's rate and jitter, the
    flight's accuracy."""
    still = document["folders"]["stationary"]["table3"]
    flight = document["folders"]["flight"]["files"]["log00"]
    return {"s": seconds, "per_s": still["estimates_per_s"], "freq_hz": still["freq_mean_hz"],
            "jitter_mm": still["jitter_mm"], "mean_mm": flight["mean_m"] * 1000,
            "rms_mm": flight["rms_m"] * 1000, "points": flight["n"]}


COLUMNS = (("s", "time [s]", ".0f"), ("per_s", "standing: per s", ".1f"),
           ("freq_hz", "1/dt [Hz]", ".1f"), ("jitter_mm", "jitter [mm]", ".3f"),
           ("mean_mm", "flight: mean [mm]", ".1f"), ("rms_mm", "RMS [mm]", ".1f"),
           ("points", "points", "d"))


def _row(name: str, f: dict) -> str:
    return f"  {name:<14}" + "".join(f"{format(f[key], spec):>{len(title) + 2}}"
                                     for key, title, spec in COLUMNS)


def _span(values: list, spec: str) -> str:
    low, high = format(min(values), spec), format(max(values), spec)
    return low if low == high else f"{low}-{high}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs of the packaged scene")
    args, _ = parser.parse_known_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        ideal = Path(tmp) / "ideal.yaml"
        ideal.write_text(f"like: {SCENES / 'default.yaml'}\n"
                         f"system_config: {SCENES / 'default-system-config.yaml'}\n"
                         "pulse_processor: ideal\n")
        for k in range(args.runs):
            out = Path(tmp) / f"run{k}"
            seconds, printed, document = run_demo(demo.DEMO_SCENE, out)
            printed = printed.replace(str(out), "lhlink-demo")  # as the quick start names it
            runs.append(figures(seconds, document))
            print(f"(run {k + 1} of {args.runs}: {seconds:.0f} s)", file=sys.stderr)
        seconds, _, document = run_demo(ideal, Path(tmp) / "ideal")
        baseline = figures(seconds, document)
    print(f"== lhlink demo, packaged scene (frames, 2021 pulse processor), {len(runs)} runs")
    print("  " + " " * 14 + "".join(f"{title:>{len(title) + 2}}" for _, title, _ in COLUMNS))
    for k, f in enumerate(runs):
        print(_row(f"run {k + 1}", f))
    print(_row("ideal sweeps", baseline))
    span = {key: _span([f[key] for f in runs], spec) for key, _, spec in COLUMNS}
    print(f"\nranges over the {len(runs)} runs: {span['s']} s; standing still {span['per_s']} "
          f"estimates a second ({span['freq_hz']} Hz as the paper counts), jitter "
          f"{span['jitter_mm']} mm; the flight's mean error {span['mean_mm']} mm "
          f"(RMS {span['rms_mm']} mm)")
    print(f"\n== what the last run printed\n{printed.rstrip()}")


if __name__ == "__main__":
    with results("demo"):
        main()
