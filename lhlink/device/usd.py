"""Start and stop uSD-card logging."""
from __future__ import annotations

from .link import Device, DeviceError


def start_logging(device: Device) -> bool:
    """Start a new log file; False if it was already logging."""
    device.require(params=["usd.canLog", "usd.logging"])
    if not int(device.get("usd.canLog")):
        raise DeviceError(f"{device.uri}: the uSD deck cannot log (usd.canLog is 0): check that "
                          "the card is in and holds a valid config.txt")
    if int(device.get("usd.logging")):
        return False
    if int(device.set("usd.logging", 1)) != 1:
        raise DeviceError(f"{device.uri}: the uSD deck did not start logging")
    return True


def stop_logging(device: Device) -> bool:
    """Stop logging (flush, write the CRC); False if it was not logging."""
    device.require(params=["usd.logging"])
    if not int(device.get("usd.logging")):
        return False
    if int(device.set("usd.logging", 0)) != 0:
        raise DeviceError(f"{device.uri}: the uSD deck did not stop logging")
    return True
