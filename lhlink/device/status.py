"""What a researcher checks before recording: decks, card, battery, Lighthouse state."""
from __future__ import annotations

from lhlink.protocol.crtp import Mem
from lhlink.protocol.firmware import (DECK_PARAMS, LIGHTHOUSE_METHODS, LIGHTHOUSE_STATUS,
                                     build_of_tag)
from lhlink.protocol.lighthouse_mem import MAX_STATIONS

from .link import Device
from .telemetry import sample

METHOD_NAMES = {value: name for name, value in LIGHTHOUSE_METHODS.items()}


def bitmap_stations(bits: int) -> list[int]:
    return [i for i in range(MAX_STATIONS) if int(bits) >> i & 1]


def read_status(device: Device) -> dict:
    cf = device.cf
    decks = {name: device.has_param(p) and device.get(p) == 1 for name, p in DECK_PARAMS.items()}
    logs = [n for n in ("pm.vbat", "lighthouse.status", "lighthouse.bsGeoVal", "lighthouse.bsCalVal")
            if device.has_log(n)]
    values = sample(device, logs) if logs else {}
    param = lambda n: int(device.get(n)) if device.has_param(n) else None  # noqa: E731
    geo, cal = values.get("lighthouse.bsGeoVal"), values.get("lighthouse.bsCalVal")
    status = values.get("lighthouse.status")
    tag = device.firmware_tag()
    return {
        "uri": device.uri,
        # the build from the version tag, as a real Crazyflie tells it (its tables do not: the
        # mock presents 2026.08's for both builds); None: a release lhlink has no build of
        "firmware": {"tag": tag, "build": None if tag is None else build_of_tag(tag)},
        "protocol_version": cf.platform.get_protocol_version(),
        "decks": decks,
        "usd": {"can_log": param("usd.canLog"), "logging": param("usd.logging")},
        "battery_v": values.get("pm.vbat"),
        "lighthouse": {
            "status": None if status is None else int(status),
            "status_text": LIGHTHOUSE_STATUS.get(None if status is None else int(status)),
            "system_type": param("lighthouse.systemType"),
            "method": METHOD_NAMES.get(param("lighthouse.method")),
            "stations_geometry": None if geo is None else bitmap_stations(geo),
            "stations_calibration": None if cal is None else bitmap_stations(cal),
        },
        "memories": {"lighthouse": device.memory(Mem.TYPE_LIGHTHOUSE) is not None,
                     "usd_log": device.memory(Mem.TYPE_USD) is not None},
    }
