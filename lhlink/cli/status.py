"""``lhlink status URI``: decks, card, battery, Lighthouse, as a researcher checks before recording."""
from __future__ import annotations

from lhlink.protocol.firmware import BUILDS

from ..device.status import read_status
from .common import add_link_options, open_device, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("status", help="what a Crazyflie has and how it is doing",
                       description="Show the firmware build (from the version tag the "
                                   "Crazyflie reports), the protocol version, decks, uSD state, "
                                   "battery, Lighthouse status and the stations with valid "
                                   "geometry and calibration.")
    p.add_argument("uri", help="radio://0/80/2M/E7E7E7E7E7, usb://0, udp://127.0.0.1:19850, ...")
    p.add_argument("--json", action="store_true", help="print as JSON")
    add_link_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    with open_device(args) as device:
        status = read_status(device)
    if args.json:
        print_json(status)
        return 0
    lh, decks = status["lighthouse"], status["decks"]
    print(f"{status['uri']}: {_firmware(status['firmware'])}, CRTP protocol "
          f"{status['protocol_version']}")
    print("  decks       " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in decks.items()))
    print(f"  uSD         can log {status['usd']['can_log']}, logging {status['usd']['logging']}")
    vbat = status["battery_v"]
    print(f"  battery     {vbat:.2f} V" if vbat is not None else "  battery     -")
    print(f"  lighthouse  LH{lh['system_type']}, {lh['method']}, {lh['status_text']}; stations "
          f"with geometry {lh['stations_geometry']}, calibration {lh['stations_calibration']}")
    return 0


def _firmware(firmware: dict) -> str:
    tag, build = firmware["tag"], firmware["build"]
    if tag is None:
        return "firmware version not reported"
    if build is None:
        return f"firmware {tag} (not a build lhlink knows: {', '.join(BUILDS)})"
    return f"firmware {tag} (build {build})"
