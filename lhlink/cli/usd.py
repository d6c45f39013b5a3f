"""``lhlink usd start|stop URI``: uSD-card logging on and off."""
from __future__ import annotations

from ..device import usd
from ..protocol.firmware import ACTIVE_MARKER_OFF
from .common import add_link_options, open_device


def add_parser(sub) -> None:
    p = sub.add_parser("usd", help="start or stop uSD-card logging",
                       description="Start a new log file on the uSD deck, or stop logging "
                                   "(the deck flushes and writes the CRC) and switch the active-marker "
                                   "LEDs off, as a session left unfinished may have left them.")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    for name, helptext in (("start", "start logging to a new file"), ("stop", "stop logging")):
        a = actions.add_parser(name, help=helptext, description=helptext.capitalize() + ".")
        a.add_argument("uri")
        add_link_options(a)
        a.set_defaults(run=run, start=name == "start")


def run(args) -> int:
    leds = ""
    with open_device(args) as device:
        changed = usd.start_logging(device) if args.start else usd.stop_logging(device)
        if not args.start and device.has_param("activeMarker.mode"):
            # what a session killed outright leaves on: the LEDs of its sync event
            if int(device.get("activeMarker.mode")) != ACTIVE_MARKER_OFF:
                device.set("activeMarker.mode", ACTIVE_MARKER_OFF)
                leds = ", active-marker LEDs switched off"
    state = "logging" if args.start else "not logging"
    print(f"{args.uri}: {state}" + ("" if changed else " (already)") + leds)
    return 0
