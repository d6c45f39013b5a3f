"""Every offline command's output on the dataset, written to a folder, or compared with one.

A refactoring must not change what a user sees: run this before it
(``python3 bench/cli_outputs.py --out BEFORE``) and after it
(``python3 bench/cli_outputs.py --out AFTER --compare BEFORE``); it prints,
per command, whether its standard output, exit status and written files are
the same (PNG files compared pixel by pixel, since their metadata may vary),
and exits 1 if any differs. The commands against a mock run on the wall clock
and are not comparable this way; they are covered by the test suite.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
from pathlib import Path

from _common import dataset_root

from lhlink.cli.main import main as lhlink


def commands(data: Path, out: Path) -> dict[str, list[str]]:
    folders = sorted(str(p) for p in data.iterdir() if p.is_dir())
    cb = data / "lh2_crossingBeam_flight"
    lh1 = data / "lh1_crossingBeam_flight"
    kf = data / "lh2_kalman_jitter"
    jit = data / "lh2_crossingBeam_jitter"
    return {
        "decode": ["decode", str(cb / "log01")],
        "decode-json": ["decode", str(lh1 / "log00"), "--json"],
        "decode-csv-npz": ["decode", str(kf / "log01"), "--csv", str(out / "csv"),
                           "--npz", str(out / "kf.npz")],
        "replay": ["replay", str(cb / "log01"), "--config", str(cb / "system-config.yaml")],
        "replay-json-out": ["replay", str(lh1 / "log00"), "--config",
                            str(lh1 / "system-config.yaml"), "--json", "--out", str(out / "cb.csv")],
        "replay-ekf": ["replay", str(kf / "log01"), "--config", str(kf / "system-config.yaml"),
                       "--estimator", "ekf", "--json", "--out", str(out / "ekf.npz")],
        "replay-frames": ["replay", str(jit / "log00"), "--config", str(jit / "system-config.yaml"),
                          "--estimator", "frames-three-sensor", "--json", "--out", str(out / "frames.csv")],
        "replay-frames-compensated": ["replay", str(jit / "log01"), "--config",
                                      str(jit / "system-config.yaml"), "--estimator",
                                      "frames-compensated"],
        "analyze": ["analyze", *folders, "--json", str(out / "analyze.json"), "--plots",
                    str(out / "plots"), "--export-tum", str(out / "tum")],
        "analyze-replay-cb": ["analyze", *[f for f in folders if "crossingBeam" in f],
                              "--estimator", "crossing-beam", "--json", str(out / "analyze-cb.json")],
        "analyze-replay-ekf": ["analyze", str(data / "lh2_kalman_flight"), str(kf),
                               "--estimator", "ekf"],
        "analyze-replay-frames": ["analyze", str(jit), "--estimator", "frames-compensated",
                                  "--json", str(out / "analyze-frames.json")],
        "bad-log": ["decode", str(data / "lh2_kalman_flight" / "system-config.yaml")],
    }


def run_all(data: Path, out: Path) -> None:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name, argv in commands(data, out).items():
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = lhlink(argv)
        text = stdout.getvalue() + f"\n[exit {code}]\n" + stderr.getvalue()
        (out / f"{name}.txt").write_text(text.replace(str(data), "DATA").replace(str(out), "OUT"))


def same_file(a: Path, b: Path) -> bool:
    if a.suffix == ".png":
        import matplotlib.image
        import numpy as np
        return np.array_equal(matplotlib.image.imread(a), matplotlib.image.imread(b))
    if a.suffix in (".json", ".txt"):
        return a.read_text() == b.read_text()
    return a.read_bytes() == b.read_bytes()


def compare(new: Path, old: Path) -> list[str]:
    names = sorted({p.relative_to(new) for p in new.rglob("*") if p.is_file()}
                   | {p.relative_to(old) for p in old.rglob("*") if p.is_file()})
    differ = []
    for name in names:
        a, b = new / name, old / name
        ok = a.exists() and b.exists() and same_file(a, b)
        print(f"{'same' if ok else 'DIFFERS':8} {name}")
        if not ok:
            differ.append(str(name))
    return differ


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path, metavar="DIR")
    args = parser.parse_args()
    run_all(dataset_root(), args.out.resolve())
    if args.compare:
        differ = compare(args.out.resolve(), args.compare.resolve())
        print(f"{len(differ)} of the outputs differ" if differ else "every output is the same")
        return 1 if differ else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
