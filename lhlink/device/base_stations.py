"""Base-station geometry and calibration to and from a Crazyflie's Lighthouse memory."""
from __future__ import annotations

import threading

from cflib.crazyflie.mem import LighthouseBsCalibration, LighthouseBsGeometry, LighthouseMemHelper

from lhlink.protocol.crtp import Mem
from lhlink.protocol.lighthouse_mem import MAX_STATIONS, Calibration, Geometry, stations_of
from lhlink.protocol.system_config import SystemConfig

from .link import Device, DeviceError
from .telemetry import Stream

SYSTEM_TYPE = "lighthouse.systemType"
RECEIVED = "lighthouse.bsReceive"  # stations whose light the deck decoded, per fifth second
LISTEN_MS = 1000  # how long (the Crazyflie's clock) to listen for stations after an upload
STALE_MS = 500
"""How long after the system type is set bsReceive may still name what the old type decoded: the
fifth-second interval the switch falls in counts the frames before it, and the firmware
publishes that interval at its end, so only the one after is clean (two intervals, and a
margin; the Crazyflie's clock, however fast the link was)."""


def _to_cflib(record):
    """Our record as cflib's object, through the bytes both sides pack identically."""
    obj = LighthouseBsGeometry() if isinstance(record, Geometry) else LighthouseBsCalibration()
    obj.set_from_mem_data(record.to_bytes())
    return obj


def _from_cflib(obj):
    data = bytearray()
    obj.add_mem_data(data)
    cls = Geometry if isinstance(obj, LighthouseBsGeometry) else Calibration
    return cls.from_bytes(bytes(data))


def _helper(device: Device) -> LighthouseMemHelper:
    device.require(params=[SYSTEM_TYPE], memories=[Mem.TYPE_LIGHTHOUSE])
    return LighthouseMemHelper(device.cf)


def _call(device: Device, start, what: str, timeout_s: float = 20.0):
    done, result = threading.Event(), {}

    def finished(value):
        result["value"] = value
        done.set()

    start(finished)
    device.wait(done, what, timeout_s)
    return result["value"]


def stations_kept(device: Device) -> int:
    """How many stations the Crazyflie's firmware keeps (its ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``),
    told by its Lighthouse memory's size."""
    return stations_of(device.memory(Mem.TYPE_LIGHTHOUSE).size)


def _check_fits(device: Device, config: SystemConfig) -> None:
    """Refuse, before writing anything, a file with stations the firmware does not keep (its
    memory refuses them, and cflib's writer would say only that something failed)."""
    kept = stations_kept(device)
    past = sorted(sid for sid in set(config.geometries) | set(config.calibrations) if sid >= kept)
    if past:
        raise DeviceError(f"{device.uri}: its firmware keeps stations 0-{kept - 1} "
                          f"(CONFIG_DECK_LIGHTHOUSE_MAX_N_BS {kept}); the file has station"
                          f"{'s' if len(past) > 1 else ''} {', '.join(map(str, past))} "
                          "(channel = id + 1): build the firmware for more, or leave them out")


def read(device: Device) -> SystemConfig:
    """The Crazyflie's current system type, and its valid geometries and calibrations."""
    helper = _helper(device)
    geos = _call(device, helper.read_all_geos, "reading geometries")
    cals = _call(device, helper.read_all_calibs, "reading calibrations")
    return SystemConfig(int(device.get(SYSTEM_TYPE)),
                        {sid: _from_cflib(g) for sid, g in geos.items() if g.valid},
                        {sid: _from_cflib(c) for sid, c in cals.items() if c.valid})


def upload(device: Device, config: SystemConfig, persist: bool = False) -> dict:
    """Set the system type, write every station, read back and compare, persist on request."""
    helper = _helper(device)
    _check_fits(device, config)
    if int(device.set(SYSTEM_TYPE, config.system_type)) != config.system_type:
        raise DeviceError(f"{device.uri}: the Crazyflie did not take systemType {config.system_type}")
    if not _call(device, lambda cb: helper.write_geos(
            {sid: _to_cflib(g) for sid, g in config.geometries.items()}, cb), "writing geometries"):
        raise DeviceError(f"{device.uri}: the Crazyflie refused a geometry write")
    if not _call(device, lambda cb: helper.write_calibs(
            {sid: _to_cflib(c) for sid, c in config.calibrations.items()}, cb), "writing calibrations"):
        raise DeviceError(f"{device.uri}: the Crazyflie refused a calibration write")
    problems = differences(config, read(device))
    if problems:
        raise DeviceError(f"{device.uri}: {problems[0]} reads back different")
    result = {"system_type": config.system_type, "geometries": sorted(config.geometries),
              "calibrations": sorted(config.calibrations), "verified": True, "persisted": None,
              "received": stations_received(device)}
    if persist:
        result["persisted"] = persist_to_flash(device, sorted(config.geometries),
                                               sorted(config.calibrations))
    return result


def forget_geometries(device: Device) -> list[int]:
    """Mark every station's geometry invalid in the Crazyflie's memory (not in its flash): it
    knows the stations' calibrations but not where they are, as in a room not yet set up. The
    stations forgotten."""
    helper = _helper(device)
    known = sorted(read(device).geometries)
    if known and not _call(device, lambda cb: helper.write_geos(
            {sid: LighthouseBsGeometry() for sid in known}, cb), "forgetting geometries"):
        raise DeviceError(f"{device.uri}: the Crazyflie refused a geometry write")
    return known
def differences(expected: SystemConfig, found: SystemConfig) -> list[str]:
    """What of ``expected`` (its system type, each station's geometry and calibration) the
    Crazyflie's ``found`` lacks or holds otherwise, as ``"geometry of station 3"``, compared as
    the firmware keeps them (float32: a file's 0.1 is the 0.1 it reads back); stations found
    beyond the expected ones are not differences (another file's, left there)."""
    problems = [] if found.system_type == expected.system_type else ["the system type"]
    for what, want, have in (("geometry", expected.geometries, found.geometries),
                             ("calibration", expected.calibrations, found.calibrations)):
        problems += [f"{what} of station {sid}" for sid, record in sorted(want.items())
                     if sid not in have or have[sid].to_bytes() != record.to_bytes()]
    return problems


def stations_received(device: Device, listen_ms: float = LISTEN_MS) -> list[int] | None:
    """The stations whose light the deck decodes with the system type now set (None: the
    firmware does not say). Empty after an upload means the stations are off, hidden, or of
    the other system: the deck decodes only the configured system's light."""
    if not device.has_log(RECEIVED):
        return None
    seen = 0
    with Stream(device, [RECEIVED], period_ms=100) as tele:
        fresh, end = tele.t_ms + STALE_MS, tele.t_ms + STALE_MS + listen_ms
        while tele.t_ms < end:
            if tele.t_ms >= fresh:
                seen |= int(tele.values[RECEIVED])
            tele.next()
    return [sid for sid in range(MAX_STATIONS) if seen >> sid & 1]


def persist_to_flash(device: Device, geometries: list[int], calibrations: list[int]) -> bool:
    answered, result = threading.Event(), {}
    loc = device.cf.loc

    def received(packet):
        if packet.type == loc.LH_PERSIST_DATA:
            result["ok"] = bool(packet.data)  # cflib decodes the success byte
            answered.set()

    loc.receivedLocationPacket.add_callback(received)
    try:
        loc.send_lh_persist_data_packet(list(geometries), list(calibrations))
        device.wait(answered, "to the persist request")
    finally:
        loc.receivedLocationPacket.remove_callback(received)
    if not result["ok"]:
        raise DeviceError(f"{device.uri}: the Crazyflie could not persist the data to flash")
    return True
