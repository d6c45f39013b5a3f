"""The firmware's event triggers: what the uSD deck can log, by name, with their payload fields.

An event is declared in the firmware with ``EVENTTRIGGER(name, type, field, ...)``;
the deck writes its payload fields first, with bare names, then the log
variables ``config.txt`` adds. Event ids are not part of the format: a build
numbers its triggers in the order they are linked, and every log's header
says which id each event got (in the dataset's logs ``lhAngle`` is 1 in some
builds and 13 in others). The payload types are ``struct`` letters, as in the
log header. Each firmware build (:data:`~.firmware.BUILDS`) links its own
triggers (:data:`BUILD_TRIGGERS`), logs its Lighthouse data in its own
(:data:`LIGHTHOUSE_EVENTS`), and can be told from a log's header
(:func:`build_of_log`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from .firmware import BUILDS, CROSSING_BEAM, DATASET_BUILD, EKF, FIRMWARE_RELEASE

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

BUILD_TRIGGERS: dict[str, tuple[str, ...]] = {
    # src/Kbuild links deck/ before modules/: activeMarkerDeck.o (deck/drivers/src), then
    # estimator.o (modules/src/estimator), the only objects of the default Crazyflie 2.1 build
    # with EVENTTRIGGER; sections_FLASH.ld keeps .eventtrigger.* in link order, unsorted. Inside
    # estimator.o the twelve come in name order, as the dataset's flow recording (a 2021 build
    # with the same twelve definitions) numbers them: estAcceleration 1, estBarometer 2,
    # estFlow 4, estGyroscope 5, estTOF 10 after an estimator.o linked first.
    FIRMWARE_RELEASE: ("activeMarkerModeChanged", "estAbsoluteHeight", "estAcceleration",
                       "estBarometer", "estDistance", "estFlow", "estGyroscope", "estPose",
                       "estPosition", "estSweepAngle", "estTDOA", "estTOF", "estYawError"),
    # the dataset's crossing-beam logs number the first four 0-3; its flow recording shows the
    # build linking estimator.c's triggers too (estGyroscope, estFlow, ...: its config_kalman.txt
    # names them), numbered here after estSweepAngle, which the mock's card has linked at 4
    DATASET_BUILD: ("activeMarkerModeChanged", "lhAngle", "lhUartFrame", "lhCrossingBeam",
                    "estSweepAngle", "estAbsoluteHeight", "estAcceleration", "estBarometer",
                    "estDistance", "estFlow", "estGyroscope", "estPose", "estPosition",
                    "estTDOA", "estTOF", "estYawError"),
}
"""The triggers each build links, in link order: ``eventtrigger.c`` gives each its index there
as its id (``eventtriggerGetId``), and ``usddeck.c`` skips a ``config.txt`` event the build
lacks."""


@dataclass(frozen=True)
class LighthouseEvents:
    """Where a build logs the Lighthouse deck's data, and under which ``lighthouse.method``
    (:data:`~.firmware.LIGHTHOUSE_METHODS`, by name) each trigger fires."""

    sweep_angles: str  # the sweep angles, one event per sensor, station and sweep
    sweep_methods: tuple[str, ...]  # the methods under which it fires
    crossing_beam: str  # one event per crossing-beam estimate (that method only)
    crossing_beam_variables: tuple[str, ...]  # the log variables it must carry (): its payload
    frames: str | None = None  # the deck's raw FPGA frames; None: the build logs none


LIGHTHOUSE_EVENTS = {
    # lighthouse_position_est.c: estimatePositionSweepsLh1/Lh2 enqueue each sweep for the EKF
    # (method 1 only), estimator.c firing estSweepAngle with the raw angle; the crossing beam
    # sets lighthouse.x/y/z and delta, then enqueues its position: estPosition, source 1
    FIRMWARE_RELEASE: LighthouseEvents("estSweepAngle", (EKF,), "estPosition",
                                       ("lighthouse.x", "lighthouse.y", "lighthouse.z",
                                        "lighthouse.delta")),
    # the dataset's deck writes every angle it consumes, whichever the method (its kalman logs
    # hold lhAngle, and no lhCrossingBeam)
    DATASET_BUILD: LighthouseEvents("lhAngle", (CROSSING_BEAM, EKF), "lhCrossingBeam", (),
                                    "lhUartFrame"),
}
"""Each build's Lighthouse triggers."""

FIXED_FREQUENCY = "fixedFrequency"
"""Not a trigger: the deck's periodic event, with no payload, only configured variables."""

POSITION_SOURCE_LIGHTHOUSE = 1
"""``estPosition``'s ``source`` for the Lighthouse deck (``stabilizer_types.h``:
``MeasurementSourceLighthouse``; 0 is the location service, an external position)."""


def event_ids(build: str) -> dict[str, int]:
    """Each trigger of ``build`` by name, with its id."""
    return {name: i for i, name in enumerate(BUILD_TRIGGERS[build])}


def build_of_log(events: Mapping[str, int]) -> str | None:
    """The build that wrote a log, from its header's events (name -> id); None when they do
    not tell.

    A build whose link order gives every event the id it has wrote it. Failing that (a build
    of another link order: the dataset's logs number ``lhAngle`` 1 in some and 13 in others),
    a log naming a trigger the current release no longer has is the dataset firmware's. A log
    of triggers every build links under ids every build gives (``activeMarkerModeChanged``
    alone) does not tell.
    """
    named = {n: i for n, i in events.items() if n != FIXED_FREQUENCY}
    exact = [b for b in BUILDS if all(event_ids(b).get(n) == i for n, i in named.items())]
    if len(exact) == 1:
        return exact[0]
    gone = set(BUILD_TRIGGERS[DATASET_BUILD]) - set(BUILD_TRIGGERS[FIRMWARE_RELEASE])
    return DATASET_BUILD if gone & set(named) else None
