"""The demo and the test suite on a loaded machine: busy processes beside them, twice the cores.

A user's laptop or a CI runner is rarely idle, and the mock, cflib and the sessions share it
with everything else: nothing may hang or fail on timing there. Each command runs once idle
(the baseline, in the same run) and then ``--runs`` times with ``--busy`` spinning processes
(default twice the cores); the script prints each run's outcome and wall time and the loaded
time as a ratio of the idle one, and exits 1 if any run failed.

    python3 bench/loaded.py                      # the demo and the default suite, 3 runs each
    python3 bench/loaded.py --only demo --runs 1
    python3 bench/loaded.py --only suite --write-results   # its section of docs/results.md
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time

from _common import ROOT, WRITE_FLAG, results

COMMANDS = {
    "demo": [sys.executable, "-m", "lhlink.cli.main", "demo", "--out", "{tmp}/demo"],
    "suite": [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
              str(ROOT / "tests")],
}


def spin() -> None:
    while True:
        pass


def timed(argv: list[str], limit_s: float) -> tuple[bool, float, str]:
    """(passed, wall seconds, the output's last line and, for a failed suite, the tests that
    failed and their first assertion lines) of one run in a fresh folder."""
    with tempfile.TemporaryDirectory(prefix="lhlink-loaded-") as tmp:
        argv = [a.format(tmp=tmp) for a in argv]
        start = time.monotonic()
        try:
            result = subprocess.run(argv, cwd=tmp, capture_output=True, text=True, timeout=limit_s)
        except subprocess.TimeoutExpired:
            return False, time.monotonic() - start, f"no end within {limit_s:g} s"
        ok = result.returncode == 0
        lines = (result.stdout if ok else result.stderr or result.stdout).strip().splitlines()
        failed = [line.split(" - ")[0] for line in result.stdout.splitlines()
                  if line.startswith(("FAILED ", "ERROR "))]
        failed += [line[:160] for line in result.stdout.splitlines() if line.startswith("E ")][:4]
        last = (lines or [""])[-1].strip()[:120]
        return ok, time.monotonic() - start, "; ".join([last] + failed)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="loaded runs of each command (default 3)")
    p.add_argument("--busy", type=int, default=2 * os.cpu_count(),
                   help="spinning processes while loaded (default twice the cores)")
    p.add_argument("--only", choices=sorted(COMMANDS), help="one command alone")
    p.add_argument("--limit", type=float, default=3600, help="seconds a run may take (default 3600)")
    p.add_argument(WRITE_FLAG, action="store_true", help="also write the figures to docs/results.md")
    args = p.parse_args()
    with results(f"loaded-{args.only}" if args.only else "loaded"):
        return run(args)


def run(args) -> int:
    failed = 0
    print(f"{os.cpu_count()} cores; loaded = {args.busy} spinning processes beside the command")
    for name in [args.only] if args.only else sorted(COMMANDS):
        ok, idle_s, last = timed(COMMANDS[name], args.limit)
        failed += not ok
        print(f"{name}: idle {'pass' if ok else 'FAIL'} in {idle_s:.0f} s ({last})", flush=True)
        busy = [multiprocessing.Process(target=spin, daemon=True) for _ in range(args.busy)]
        for proc in busy:
            proc.start()
        try:
            for k in range(args.runs):
                ok, wall_s, last = timed(COMMANDS[name], args.limit)
                failed += not ok
                print(f"{name}: loaded run {k + 1} {'pass' if ok else 'FAIL'} in {wall_s:.0f} s, "
                      f"{wall_s / idle_s:.1f}x idle ({last})", flush=True)
        finally:
            for proc in busy:
                proc.terminate()
                proc.join()
    print("all passed" if not failed else f"{failed} run(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
