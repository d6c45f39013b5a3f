"""What the firmware's parameter and log values mean, where lhlink reads or sets them.

These are the values of the Crazyflie firmware's Lighthouse, deck and uSD
parameters and the table of every parameter and log variable of the current release,
with C types and flags (``firmware_toc.csv``, read by :func:`toc`).
"""
from __future__ import annotations

import csv
import functools
import io
from dataclasses import dataclass
from importlib import resources

CROSSING_BEAM, EKF = "crossing-beam", "ekf"
"""The firmware's two Lighthouse methods by name (and the estimators replaying them offline)."""

LIGHTHOUSE_METHODS = {CROSSING_BEAM: 0, EKF: 1}
"""``lighthouse.method``: 0 crossing beam, 1 sweep angles into the EKF."""

LIGHTHOUSE_STATUS = {0: "not receiving", 1: "missing data", 2: "feeding the estimator"}
"""``lighthouse.status`` (log u8)."""

DECK_PARAMS = {"lighthouse": "deck.bcLighthouse4", "usd": "deck.bcUSD",
               "active_marker": "deck.bcActiveMarker"}
"""The ``deck.bc*`` parameters (u8, read-only) that say a deck is attached."""

ACTIVE_MARKER_OFF, ACTIVE_MARKER_ON = 0, 1
"""``activeMarker.mode``: switching it logs ``activeMarkerModeChanged``, the clock-sync event."""


FIRMWARE_RELEASE = "2026.08"
"""The crazyflie-firmware release whose parameter and log table ``firmware_toc.csv`` holds: a
Crazyflie bought today runs it, and so does the mock unless told otherwise."""

DATASET_BUILD = "2021"
"""The firmware build the public dataset was recorded with (a 2021 development build whose
Lighthouse deck logs ``lhAngle``, ``lhUartFrame`` and ``lhCrossingBeam``), whose pulse
processors lhlink follows rule for rule."""

BUILDS = (FIRMWARE_RELEASE, DATASET_BUILD)
"""The firmware builds lhlink knows, by the names ``--firmware`` and a scene's ``firmware``
take: each has its triggers (:mod:`.events`) and its Lighthouse path."""

BUILD_TAGS = {FIRMWARE_RELEASE: FIRMWARE_RELEASE, DATASET_BUILD: "2021.06"}
"""The version tag (the firmware's ``V_STAG``) a Crazyflie of each build reports, as the mock
answers it: 2021.06 is the first release with ``estimator.c``'s triggers, which the 2021 build's
card links beside the deck's own."""


def build_of_tag(tag: str) -> str | None:
    """The build a Crazyflie's version tag names, None for a release lhlink has no build of.

    The tag is what the platform port's version channel answers (``platformservice.c``,
    ``getFirmwareVersion``: ``V_STAG``), as ``tools/make/versionTemplate.py`` makes it from
    ``git describe``: the release (``2026.08``), then `` +N`` for a build N commits after it;
    a release candidate (``2026.08-rc1``) counts as its release.
    """
    words = tag.replace("\0", " ").split()
    release = words[0].split("-")[0] if words else ""
    if release == BUILD_TAGS[FIRMWARE_RELEASE]:
        return FIRMWARE_RELEASE
    if release.split(".")[0] == DATASET_BUILD:
        return DATASET_BUILD
    return None


@dataclass(frozen=True)
class TocEntry:
    """One parameter or log variable as a Crazyflie 2.1 on the default build presents it."""

    kind: str  # "param" or "log"
    group: str
    name: str
    ctype: str  # C type: uint8_t ... double
    read_only: bool = False  # parameters only
    persistent: bool = False  # parameters only: storable in the EEPROM
    core: bool = False  # part of the firmware's stable interface
    source: str = ""  # the file that defines it, in the firmware repository

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


@functools.lru_cache(maxsize=None)
def toc(kind: str | None = None) -> tuple[TocEntry, ...]:
    """Every parameter (``kind="param"``) or log variable (``"log"``), or both, in table order."""
    text = resources.files(__package__).joinpath("firmware_toc.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(io.StringIO(text))
    entries = tuple(TocEntry(r["kind"], r["group"], r["name"], r["ctype"], r["read_only"] == "1",
                             r["persistent"] == "1", r["core"] == "1", r["source"]) for r in rows)
    return tuple(e for e in entries if kind is None or e.kind == kind)


def log_variable_names() -> frozenset[str]:
    """``group.name`` of every log variable: what ``config.txt`` may name."""
    return frozenset(e.full_name for e in toc("log"))
