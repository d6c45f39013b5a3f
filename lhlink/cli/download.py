"""``lhlink download URI -o FILE``: the last closed uSD log, fast and verified."""
from __future__ import annotations

from pathlib import Path

from ..device import download
from .common import add_link_options, byte_progress, open_device, say


def add_parser(sub) -> None:
    p = sub.add_parser("download", help="download the last closed uSD log over the link",
                       description="Download the last closed uSD log (memory 0x16) with many "
                                   "reads in flight, check its CRC, and write it atomically. "
                                   "A broken download leaves FILE.part for --resume.")
    p.add_argument("uri")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="FILE")
    p.add_argument("--force", action="store_true",
                   help="overwrite FILE, and start over a broken download's FILE.part, if they "
                        "exist (a symlink is never written through)")
    p.add_argument("--resume", action="store_true", help="continue from FILE.part")
    add_link_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    download.check_destination(args.output, args.force, args.resume)  # before connecting
    with open_device(args) as device:
        result = download.download_log(device, args.output, force=args.force, resume=args.resume,
                                       progress=byte_progress("downloading"), say=say)
    resumed = f", resumed at byte {result.resumed_from}" if result.resumed_from else ""
    print(f"{result.path}: {result.size} bytes, CRC ok, {result.bytes_per_s / 1000:.1f} kB/s{resumed}")
    return 0
