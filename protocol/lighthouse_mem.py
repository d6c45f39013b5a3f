"""Lighthouse base-station records as the firmware keeps them in memory type 0x14.

Geometry (where a station is) and calibration (how its rotor deviates from the
ideal) for up to 16 stations, each record at its own page. The packing is
cflib's ``LighthouseBsGeometry`` / ``LighthouseBsCalibration``: little-endian
float32, then a valid byte.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

import numpy as np

from . import output
from .errors import LighthouseMemError

MAX_STATIONS = 16
"""The most stations any firmware build keeps (the top of ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``'s
range, Kconfig): the address space of the memory's records."""
MIN_STATIONS = 2  # the bottom of that range
DEFAULT_STATIONS = 4  # its default (src/deck/drivers/src/Kconfig, firmware 2026.08)
GEOMETRY_BASE = 0x0000
CALIBRATION_BASE = 0x1000
PAGE = 0x100
GEOMETRY_SIZE = 12 * 4 + 1  # origin f32[3], rotation f32[9] row-major, valid u8
SWEEP_FIELDS = ("phase", "tilt", "curve", "gibmag", "gibphase", "ogeemag", "ogeephase")
CALIBRATION_SIZE = 2 * len(SWEEP_FIELDS) * 4 + 4 + 1  # two sweeps, uid u32, valid u8

_GEOMETRY = struct.Struct("<12f?")
_CALIBRATION = struct.Struct("<14fI?")


def memory_size(stations: int = MAX_STATIONS) -> int:
    """The size the firmware reports for the Lighthouse memory: its calibrations' end, with
    ``stations`` of them (lighthouse_position_est.c ``handleMemGetSize``)."""
    return CALIBRATION_BASE + CALIBRATION_SIZE * stations


def stations_of(size: int) -> int:
    """How many stations a Lighthouse memory of ``size`` bytes keeps (the build's
    ``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``): the inverse of :func:`memory_size`."""
    return max(0, min(MAX_STATIONS, (size - CALIBRATION_BASE) // CALIBRATION_SIZE))


def geometry_address(station: int) -> int:
    _check_station(station)
    return GEOMETRY_BASE + PAGE * station


def calibration_address(station: int) -> int:
    _check_station(station)
    return CALIBRATION_BASE + PAGE * station


def record_at(address: int) -> tuple[str, int, int]:
    """``(kind, station, offset in record)`` for an address; kind is geometry or calibration."""
    if address < 0:
        raise LighthouseMemError(f"address {address} is negative")
    if address >= CALIBRATION_BASE:
        kind, base, size = "calibration", CALIBRATION_BASE, CALIBRATION_SIZE
    else:
        kind, base, size = "geometry", GEOMETRY_BASE, GEOMETRY_SIZE
    station, offset = divmod(address - base, PAGE)
    if station >= MAX_STATIONS or offset >= size:
        raise LighthouseMemError(f"address 0x{address:04X} is outside every {kind} record")
    return kind, station, offset


def _check_station(station: int) -> None:
    if not 0 <= station < MAX_STATIONS:
        raise LighthouseMemError(f"base station {station} is outside 0..{MAX_STATIONS - 1}")


@dataclass
class Geometry:
    """A base station's pose in the Lighthouse frame: rotor frame to world."""

    origin: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    rotation: np.ndarray = field(default_factory=lambda: np.zeros((3, 3), np.float32))
    valid: bool = False

    def __post_init__(self):
        self.origin = np.asarray(self.origin, np.float32).reshape(3)
        self.rotation = np.asarray(self.rotation, np.float32).reshape(3, 3)

    def to_bytes(self) -> bytes:
        return _GEOMETRY.pack(*self.origin.tolist(), *self.rotation.ravel().tolist(), self.valid)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Geometry":
        if len(data) != GEOMETRY_SIZE:
            raise LighthouseMemError(f"geometry record is {len(data)} bytes, expected {GEOMETRY_SIZE}")
        values = _GEOMETRY.unpack(data)
        return cls(np.array(values[:3], np.float32), np.array(values[3:12], np.float32), values[12])

    def __eq__(self, other) -> bool:
        return (isinstance(other, Geometry) and self.valid == other.valid
                and np.array_equal(self.origin, other.origin)
                and np.array_equal(self.rotation, other.rotation))


@dataclass
class SweepCalibration:
    """One rotor sweep's factory calibration (the firmware's float32 values)."""

    phase: float = 0.0
    tilt: float = 0.0
    curve: float = 0.0
    gibmag: float = 0.0
    gibphase: float = 0.0
    ogeemag: float = 0.0
    ogeephase: float = 0.0

    def values(self) -> tuple[float, ...]:
        return tuple(getattr(self, name) for name in SWEEP_FIELDS)


@dataclass
class Calibration:
    sweeps: tuple[SweepCalibration, SweepCalibration] = field(
        default_factory=lambda: (SweepCalibration(), SweepCalibration()))
    uid: int = 0
    valid: bool = False

    def to_bytes(self) -> bytes:
        return _CALIBRATION.pack(*self.sweeps[0].values(), *self.sweeps[1].values(),
                                 self.uid, self.valid)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Calibration":
        if len(data) != CALIBRATION_SIZE:
            raise LighthouseMemError(
                f"calibration record is {len(data)} bytes, expected {CALIBRATION_SIZE}")
        values = _CALIBRATION.unpack(data)
        n = len(SWEEP_FIELDS)
        sweeps = (SweepCalibration(*values[:n]), SweepCalibration(*values[n:2 * n]))
        return cls(sweeps, values[2 * n], values[2 * n + 1])


def loads(data: bytes) -> Geometry | Calibration:
    """One record from its bytes, told apart by size: 49 bytes geometry, 61 calibration."""
    if len(data) == GEOMETRY_SIZE:
        return Geometry.from_bytes(data)
    if len(data) == CALIBRATION_SIZE:
        return Calibration.from_bytes(data)
    raise LighthouseMemError(f"a Lighthouse record is {GEOMETRY_SIZE} (geometry) or "
                             f"{CALIBRATION_SIZE} (calibration) bytes, not {len(data)}")


def dumps(record: Geometry | Calibration) -> bytes:
    """A record's bytes, as the firmware keeps it at its address."""
    return record.to_bytes()


def load(path: str | os.PathLike) -> Geometry | Calibration:
    """A record saved with :func:`dump` (or read raw from the memory)."""
    with open(path, "rb") as f:
        return loads(f.read())


def dump(record: Geometry | Calibration, path: str | os.PathLike, force: bool = False) -> None:
    output.write(path, dumps(record), force)
