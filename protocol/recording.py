"""How a recording folder names its files: the deck's ``logNN``, the room's ``mocapNN.npy``.

The uSD deck names a log from ``config.txt``'s stem plus a two-digit counter,
taking the first free number; the motion capture of the same recording takes
the log's number; the folder's ``system-config.yaml`` holds the stations the
Crazyflie estimated with. One place for the pairing, so the analysis, the
tuning, the session and the mock cannot disagree about it.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

LOG_STEM = "log"
SYSTEM_CONFIG = "system-config.yaml"
PARTIAL = ".part"
"""A broken download of ``FILE`` keeps ``FILE.part`` (and ``FILE.part.json``) for a resume."""
SESSIONS = "session.json"  # what ``lhlink session`` recorded into the folder, newest last
_LOG = re.compile(r"^(?P<stem>.+?)(?P<number>\d\d)$")
_MOCAP = re.compile(r"^mocap\d\d\.npy$")


def log_name(number: int, stem: str = LOG_STEM) -> str:
    return f"{stem}{number:02d}"


def mocap_name(number: int) -> str:
    return f"mocap{number:02d}.npy"


def number_of(log: str | Path) -> int:
    """The two-digit number a log's name ends with (``log07`` -> 7)."""
    match = _LOG.match(Path(log).name)
    if not match:
        raise ValueError(f"{Path(log).name!r} is not a <stem>NN log name")
    return int(match["number"])


def mocap_for(log: str | Path) -> Path:
    """The motion-capture file that belongs to a log: same folder, same number."""
    log = Path(log)
    return log.with_name(mocap_name(number_of(log)))


def logs(folder: str | Path, stem: str = LOG_STEM) -> list[Path]:
    """The folder's ``<stem>NN`` files, by number."""
    folder = Path(folder)
    pattern = re.compile(rf"^{re.escape(stem)}\d\d$")
    return sorted(p for p in folder.iterdir() if pattern.match(p.name) and p.is_file())


def mocaps(folder: str | Path) -> list[Path]:
    """The folder's ``mocapNN.npy`` files, by number."""
    return sorted(p for p in Path(folder).iterdir() if _MOCAP.match(p.name) and p.is_file())


def next_free_number(folder: str | Path, stem: str = LOG_STEM) -> int:
    """The first number with no log, mocap file or broken download of the log in ``folder``
    (anything of the name taken, a dangling symlink too), as the deck picks."""
    folder = Path(folder)
    n = 0
    while any(os.path.lexists(folder / name) for name in (
            log_name(n, stem), mocap_name(n), log_name(n, stem) + PARTIAL)):
        n += 1
    return n
