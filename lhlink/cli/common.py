"""What every subcommand shares: one-line errors and files that are never overwritten unasked."""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path


class CliError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


def refuse_overwrite(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise CliError(f"{path} exists; pass --force to overwrite it")


def write_atomic(path: Path, data: bytes, force: bool = False) -> None:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    refuse_overwrite(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def progress(items, description: str, unit: str = "item"):
    """A progress bar on stderr for loops that take more than a moment (silent when not a tty)."""
    from tqdm import tqdm
    return tqdm(items, desc=description, unit=unit, leave=False,
                disable=not sys.stderr.isatty())
