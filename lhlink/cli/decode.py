"""``lhlink decode LOG``: what a uSD log holds, as text, JSON, CSV or npz."""
from __future__ import annotations

import functools
import io
from pathlib import Path

import numpy as np

from lhlink.protocol import usdlog
from lhlink.protocol.errors import FormatError

from .common import CliError, print_json, refuse_overwrite, write_atomic


def add_parser(sub) -> None:
    p = sub.add_parser("decode", help="summarise or export a uSD-card log",
                       description="Decode a uSD-card deck log and summarise its events.")
    p.add_argument("log", type=Path, help="binary log file (logNN)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--csv", type=Path, metavar="DIR", help="write one CSV per event into DIR")
    p.add_argument("--npz", type=Path, metavar="FILE", help="write arrays named event/field")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(run=run)


def summary(log: usdlog.UsdLog) -> dict:
    events = {}
    for name, event in log.events.items():
        t = event.timestamp_ms
        entry = {"fields": [f.name for f in event.type.fields], "count": len(event),
                 "t_first_ms": float(t[0]) if len(t) else None,
                 "t_last_ms": float(t[-1]) if len(t) else None}
        span_s = (t[-1] - t[0]) / 1000 if len(t) > 1 else 0
        entry["rate_hz"] = (len(t) - 1) / span_s if span_s > 0 else None
        events[name] = entry
    return {"version": log.version, "crc_ok": log.crc_ok, "truncated": log.truncated,
            "ending": log.ending,
            "bytes_decoded": log.bytes_decoded, "size": log.size, "events": events}


def run(args) -> int:
    try:
        log = usdlog.load(args.log)
    except FormatError as e:
        raise CliError(f"{args.log}: {e}") from None
    info = summary(log)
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
    folder.mkdir(parents=True, exist_ok=True)
    targets = {name: folder / f"{name}.csv" for name in log.events}
    for path in targets.values():
        refuse_overwrite(path, force)
    for name, event in log.events.items():
        columns = [event.timestamp_ms, event.timestamp_raw] + list(event.fields.values())
        lines = [",".join(["timestamp_ms", "timestamp_raw"] + list(event.fields))]
        if len(event):
            # numpy's str() of a float32 is its shortest float32 repr, so no digits are invented
            rows = functools.reduce(lambda a, b: np.char.add(np.char.add(a, ","), b),
                                    [c.astype(str) for c in columns])
            lines += rows.tolist()
        write_atomic(targets[name], ("\n".join(lines) + "\n").encode(), force=True)


def _write_npz(log: usdlog.UsdLog, path: Path, force: bool) -> None:
    refuse_overwrite(path, force)
    arrays = {}
    for name, event in log.events.items():
        arrays[f"{name}/timestamp"] = event.timestamp_ms
        arrays[f"{name}/timestamp_raw"] = event.timestamp_raw
        for field, values in event.fields.items():
            arrays[f"{name}/{field}"] = values
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_atomic(path, buffer.getvalue(), force=True)
