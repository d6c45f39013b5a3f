"""The firmware's event triggers: what the uSD deck can log, by name, with their payload fields.

An event is declared in the firmware with ``EVENTTRIGGER(name, type, field, ...)``;
the deck writes its payload fields first, with bare names, then the log
variables ``config.txt`` adds. Event ids are not part of the format: a build
numbers its triggers in the order they are linked, and every log's header
says which id each event got (in the dataset's logs ``lhAngle`` is 1 in some
builds and 13 in others). The payload types are ``struct`` letters, as in the
log header.
"""
from __future__ import annotations

TRIGGERS: dict[str, tuple[tuple[str, str], ...]] = {
    # the dataset's firmware (2021), the Lighthouse deck's raw and processed data
    "activeMarkerModeChanged": (("mode", "B"),),
    "lhAngle": (("sensor", "B"), ("basestation", "B"), ("sweep", "B"), ("angle", "f"),
                ("correctedAngle", "f")),
    "lhUartFrame": (("sensor", "B"), ("basestation", "B"), ("offset", "I"),
                    ("timestampFPGA", "I"), ("timestamp2FPGA", "I")),
    "lhCrossingBeam": (("x", "f"), ("y", "f"), ("z", "f"), ("delta", "f")),
    # the estimator's measurement events (modules/src/estimator/estimator.c, 2026.08)
    "estTDOA": (("idA", "B"), ("idB", "B"), ("distanceDiff", "f")),
    "estPosition": (("source", "B"),),
    "estPose": (),
    "estDistance": (("id", "B"), ("distance", "f")),
    "estTOF": (),
    "estAbsoluteHeight": (),
    "estFlow": (),
    "estYawError": (("yawError", "f"),),
    "estSweepAngle": (("sensorId", "B"), ("baseStationId", "B"), ("sweepId", "B"), ("t", "f"),
                      ("sweepAngle", "f")),
    "estGyroscope": (),
    "estAcceleration": (),
    "estBarometer": (),
}
"""Every trigger either firmware declares, with its payload fields (name, struct letter)."""

FIRMWARE_2021_ONLY = frozenset({"lhAngle", "lhUartFrame", "lhCrossingBeam"})
"""Triggers of the dataset's firmware that the current release no longer has (its raw
Lighthouse angles are ``estSweepAngle``)."""

FIXED_FREQUENCY = "fixedFrequency"
"""Not a trigger: the deck's periodic event, with no payload, only configured variables."""
