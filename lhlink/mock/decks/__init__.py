"""The decks a simulated Crazyflie can carry, and the three the paper's carries always.

Every deck presents what the firmware shows of it: its 1-wire memory (vendor
and product id, driver name), its ``deck.bc*`` parameter, and for some an
entry in the deck memory. The Lighthouse, uSD-card and active-marker decks
are simulated in full (:mod:`.lighthouse`, :mod:`.usd`); others a scene adds
(a Flow deck for scripts that look for one) are present with their
parameters, and a Flow deck's range sensor reads the body's height.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DeckKind:
    vid: int
    pid: int
    driver: str  # the firmware driver's name, in the 1-wire memory and the deck memory
    param: str  # its deck.bc* parameter
    memory_bits: int = 0  # the deck memory's capability bits (0: the deck has no memory of its own)


CATALOG = {
    "active_marker": DeckKind(0xBC, 0x11, "bcActiveM", "deck.bcActiveMarker"),
    "lighthouse": DeckKind(0xBC, 0x10, "bcLighthouse4", "deck.bcLighthouse4", 1 | 2 | 4 | 16),
    "usd": DeckKind(0xBC, 0x08, "bcUSD", "deck.bcUSD"),
    "flow2": DeckKind(0xBC, 0x0F, "bcFlow2", "deck.bcFlow2"),
    "zranger2": DeckKind(0xBC, 0x0E, "bcZRanger2", "deck.bcZRanger2"),
    "multiranger": DeckKind(0xBC, 0x0C, "bcMultiranger", "deck.bcMultiranger"),
    "led_ring": DeckKind(0xBC, 0x01, "bcLedRing", "deck.bcLedRing"),
}
"""Vendor and product ids as the firmware's deck drivers declare them."""
PAPER_DECKS = ("active_marker", "lighthouse", "usd")
"""Top to bottom, as on the paper's Crazyflie (Fig. 5)."""
