"""``lhlink decode LOG``: what a uSD log holds, as text, JSON, CSV or npz."""
from __future__ import annotations

from pathlib import Path

from lhlink.protocol import output, usdlog
from lhlink.protocol.errors import FormatError

from .common import CliError, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("decode", help="summarise or export a uSD-card log",
                       description="Decode a uSD-card deck log and summarise its events.")
    p.add_argument("log", type=Path, help="binary log file (logNN)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--csv", type=Path, metavar="DIR",
                   help="write one CSV per event into DIR, named after the event (a name that is "
                        "not a plain file name is cleaned and tagged with a hash of it)")
    p.add_argument("--npz", type=Path, metavar="FILE", help="write arrays named event/field")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(run=run)


def run(args) -> int:
    try:
        log = usdlog.load(args.log)
    except FormatError as e:
        raise CliError(f"{args.log}: {e}") from None
    info = log.summary()
    if args.json:
        print_json(info)
    else:
        _print_summary(args.log, info)
    if args.csv:
        _write_csv(log, args.csv, args.force)
    if args.npz:
        _write_npz(log, args.npz, args.force)
    return 0


def _print_summary(path: Path, info: dict) -> None:
    print(f"{path}: version {info['version']}, {info['size']} bytes, {info['ending']}, "
          f"decoded {info['bytes_decoded']} bytes")
    print(f"{'event':<26}{'count':>8}{'first ms':>14}{'last ms':>14}{'rate Hz':>10}  fields")
    for name, e in info["events"].items():
        first = f"{e['t_first_ms']:.3f}" if e["count"] else "-"
        last = f"{e['t_last_ms']:.3f}" if e["count"] else "-"
        rate = f"{e['rate_hz']:.2f}" if e["rate_hz"] else "-"
        print(f"{name:<26}{e['count']:>8}{first:>14}{last:>14}{rate:>10}  {', '.join(e['fields'])}")


def _write_csv(log: usdlog.UsdLog, folder: Path, force: bool) -> None:
    """``EVENT.csv`` per event; the names come from the log's header, so only as made safe."""
    tables = usdlog.csv_tables(log)
    stems = output.safe_names(tables)
    targets = {name: folder / f"{stems[name]}.csv" for name in tables}
    for path in targets.values():
        output.check(path, force)
    for name, text in tables.items():
        output.write(targets[name], text, force)


def _write_npz(log: usdlog.UsdLog, path: Path, force: bool) -> None:
    output.check(path, force)
    output.write(path, usdlog.npz_bytes(log), force)
