"""What every subcommand shares: one-line errors and files that are never overwritten unasked."""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from ..device.timeouts import CONNECT_TIMEOUT_S, OPERATION_TIMEOUT_S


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
        os.chmod(tmp, 0o666 & ~_umask())  # as an ordinary new file, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def json_text(obj) -> str:
    """JSON with NaN (a figure that could not be computed) written as null, as JSON has no NaN."""
    def clean(value):
        if isinstance(value, float) and value != value:
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    return json.dumps(clean(obj), indent=2, allow_nan=False)


def print_json(obj) -> None:
    sys.stdout.write(json_text(obj) + "\n")


def progress(items, description: str, unit: str = "item"):
    """A progress bar on stderr for loops that take more than a moment (silent when not a tty)."""
    from tqdm import tqdm
    return tqdm(items, desc=description, unit=unit, leave=False,
                disable=not sys.stderr.isatty())


def add_link_options(p) -> None:
    p.add_argument("--timeout", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                   help="seconds a connection may go without an answer while the Crazyflie sends "
                        f"its tables (default {CONNECT_TIMEOUT_S:g})")
    p.add_argument("--op-timeout", type=float, default=OPERATION_TIMEOUT_S, metavar="S",
                   help="seconds to wait for each operation's answer "
                        f"(default {OPERATION_TIMEOUT_S:g})")


def open_device(args, uri: str | None = None):
    """Connect to ``uri`` (default ``args.uri``) as the link options say; DeviceError explains
    failures in one line."""
    from ..device.link import connect
    for option, value in (("--timeout", args.timeout), ("--op-timeout", args.op_timeout)):
        if not 0 < value < 1e6:
            raise CliError(f"{option} {value}: seconds above 0")
    return connect(uri or args.uri, timeout_s=args.timeout, op_timeout_s=args.op_timeout)


def byte_progress(description: str, position: int | None = None):
    """A factory of byte progress bars (with bytes/s) for downloads (``position``: its line, when
    several run at once)."""
    def make(total: int, initial: int = 0):
        from tqdm import tqdm
        return tqdm(total=total, initial=initial, desc=description, unit="B", unit_scale=True,
                    leave=False, position=position, disable=not sys.stderr.isatty())
    return make


def say(text: str) -> None:
    print(f"lhlink: {text}", file=sys.stderr)
