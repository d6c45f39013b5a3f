"""What the firmware's parameter and log values mean, where lhlink reads or sets them.

These are the values of the Crazyflie firmware's Lighthouse, deck and uSD
parameters (the table of every parameter and log variable with types and
flags is the mock's data file ``lhlink/mock/firmware/toc.csv``).
"""
from __future__ import annotations

LIGHTHOUSE_METHODS = {"crossing-beam": 0, "ekf": 1}
"""``lighthouse.method``: 0 crossing beam, 1 sweep angles into the EKF."""

LIGHTHOUSE_STATUS = {0: "not receiving", 1: "missing data", 2: "feeding the estimator"}
"""``lighthouse.status`` (log u8)."""

DECK_PARAMS = {"lighthouse": "deck.bcLighthouse4", "usd": "deck.bcUSD",
               "active_marker": "deck.bcActiveMarker"}
"""The ``deck.bc*`` parameters (u8, read-only) that say a deck is attached."""

ACTIVE_MARKER_OFF, ACTIVE_MARKER_ON = 0, 1
"""``activeMarker.mode``: switching it logs ``activeMarkerModeChanged``, the clock-sync event."""
