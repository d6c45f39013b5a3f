"""What every subcommand shares: one-line errors, JSON, progress bars and link options (files
are written by ``lhlink.protocol.output``: never over a file unasked, never through a symlink)."""
from __future__ import annotations

import argparse
import json
import sys

from ..device.timeouts import CONNECT_TIMEOUT_S, OPERATION_TIMEOUT_S
from ..errors import ChoiceError, LhlinkError
from ..estimate import registry


class CliError(LhlinkError):
    """A user-facing failure: printed as one line, exit status 2."""


class ParseRefusal(CliError):
    """A command line refused while it is read (a former spelling): ``prog`` names the command."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog


class EstimatorOption(argparse.Action):
    """``--estimator NAME``: the registry's entry for NAME among ``among``, resolved as the
    command line is read; a former spelling is refused in one line naming the new one."""

    def __init__(self, option_strings, dest, among: dict, **kwargs):
        super().__init__(option_strings, dest, metavar="{" + ",".join(among) + "}", **kwargs)
        self.among = among

    def __call__(self, parser, namespace, value, option_string=None):
        try:
            setattr(namespace, self.dest, registry.estimator(value, self.among))
        except registry.RenamedError as e:
            raise ParseRefusal(parser.prog, f"{option_string} {value} is now {option_string} "
                                            f"{e.new.name}") from None
        except ChoiceError:
            raise argparse.ArgumentError(self, f"invalid choice: {value!r} (choose from "
                                               f"{', '.join(map(repr, self.among))})") from None


class Retired(argparse.Action):
    """An option that is gone: refused in one line, ``now(value)`` saying what replaced it."""

    def __init__(self, option_strings, dest, now, **kwargs):
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.now = now

    def __call__(self, parser, namespace, value, option_string=None):
        given = option_string if value in (None, []) else f"{option_string} {value}"
        raise ParseRefusal(parser.prog, f"{given} is now {self.now(value)}")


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


def progress(items, description: str, unit: str = "item", total: int | None = None):
    """A progress bar on stderr for loops that take more than a moment (silent when not a tty);
    ``items`` None and a ``total``: a bar moved by its ``update()``."""
    from tqdm import tqdm
    return tqdm(items, desc=description, unit=unit, leave=False, total=total,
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
