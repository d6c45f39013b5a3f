"""Helpers for the bench scripts: find the dataset, time a call robustly, and write the
figures a script prints into ``docs/results.md``."""
from __future__ import annotations

import contextlib
import datetime
import io
import os
import platform
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for _path in (str(ROOT), str(ROOT / "tests")):
    if _path not in sys.path:  # (a spawned process has its parent's path, in its order)
        sys.path.insert(0, _path)

RESULTS = ROOT / "docs" / "results.md"
WRITE_FLAG = "--write-results"
"""On a bench script's command line: also write its figures into :data:`RESULTS`."""

_dataset = None  # the dataset the run used, once dataset_root() found it


def dataset_root() -> Path:
    """The folder of scenario folders: ``$LHLINK_DATASET`` (a clone's root or its ``data/``)
    or ``../shared/dataset``, as the tests find it."""
    global _dataset
    from support import dataset_root as find
    path = find()
    if path is None:
        sys.exit("no dataset at $LHLINK_DATASET or ../shared/dataset: set LHLINK_DATASET")
    _dataset = path
    return path


def best_time(fn, repeat: int = 7) -> float:
    """Fastest of ``repeat`` runs: the least disturbed by other load on the machine."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def largest_log(pattern: str):
    """The largest shared log matching ``pattern``, decoded, with its folder's Lighthouse system."""
    from lhlink.estimate.system import LighthouseSystem
    from lhlink.protocol import system_config, usdlog
    path = max(dataset_root().glob(pattern), key=lambda p: p.stat().st_size)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    return path, usdlog.load(path), system


class _Tee(io.TextIOBase):
    """Standard output that also keeps what passed through it."""

    def __init__(self, out):
        self.out, self.kept = out, io.StringIO()

    def write(self, text: str) -> int:
        self.kept.write(text)
        return self.out.write(text)

    def flush(self) -> None:
        self.out.flush()


@contextlib.contextmanager
def results(name: str):
    """Print as usual; with ``--write-results`` on the command line, the figures printed inside
    the block also replace the section ``name`` of docs/results.md (:func:`write_results`), so
    the page shows what the script printed, never a figure copied by hand."""
    if WRITE_FLAG not in sys.argv[1:]:
        yield
        return
    start_load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        yield
    write_results(name, tee.kept.getvalue(), start_load)


def write_results(name: str, figures: str, load: float | None = None) -> None:
    """Replace what stands between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->`` in
    docs/results.md with ``figures`` (a script's printed output) under a line saying which
    command printed them, when, on which machine (cores, and the load average when it began:
    timings depend on both) and at which commit, on which dataset."""
    begin, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    text = RESULTS.read_text()
    pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
    if not pattern.search(text):
        sys.exit(f"{RESULTS}: no section {begin} ... {end} to write")
    body = "\n".join(line.rstrip() for line in figures.strip("\n").splitlines())
    section = f"{begin}\n{_provenance(load)}\n\n```\n{body}\n```\n{end}"
    tmp = RESULTS.with_name(RESULTS.name + ".tmp")
    tmp.write_text(pattern.sub(lambda _: section, text, count=1))
    os.replace(tmp, RESULTS)  # whole or not at all
    print(f"(written to {RESULTS.relative_to(ROOT)}, section {name})", file=sys.stderr)


def _provenance(load: float | None) -> str:
    args = [a for a in sys.argv[1:] if a != WRITE_FLAG]
    script = Path(sys.argv[0]).resolve()
    script = script.relative_to(ROOT) if script.is_relative_to(ROOT) else script.name
    command = shlex.join(["python3", str(script), *args])
    machine = f"{os.cpu_count()} cores ({platform.machine()}), Python {platform.python_version()}"
    if load is not None:
        machine += f", load average {load:.1f} at the start"
    line = (f"Printed by `{command}` on {datetime.date.today().isoformat()}, {machine}, "
            f"commit {_commit()}")
    if _dataset is not None:
        folders = [p for p in _dataset.iterdir() if p.is_dir() and any(p.glob("log[0-9][0-9]"))]
        logs = sum(len(list(p.glob("log[0-9][0-9]"))) for p in folders)
        line += f"; dataset: {len(folders)} scenario folders, {logs} logs"
    return line + "."


def _commit() -> str:
    """The checkout's commit, and whether code differed from it (this page's own edits aside)."""
    def git(*args):
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              timeout=10).stdout.strip()
    try:
        commit = git("rev-parse", "--short", "HEAD")
        changed = git("status", "--porcelain", "--untracked-files=no", "--", ".",
                      f":(exclude){RESULTS.relative_to(ROOT).as_posix()}")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (commit or "unknown") + (" with uncommitted changes" if changed else "")
