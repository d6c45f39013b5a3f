"""The Lighthouse (0x14) and uSD-log (0x16) memories, with the firmware's access rules."""
from __future__ import annotations

from lhlink.protocol.crtp import Mem
from lhlink.protocol.lighthouse_mem import (CALIBRATION_SIZE, GEOMETRY_SIZE, MAX_STATIONS, Calibration,
                                     Geometry, calibration_address, geometry_address,
                                     memory_size, record_at)
from lhlink.protocol.errors import LighthouseMemError


class LighthouseMemory:
    """Geometry and calibration records of 16 stations; the deck reads them on every estimate.

    A read or write must stay inside one record. A write that does not carry
    the valid byte (the record's last) marks the record invalid, so a record
    is valid only once it has been written whole, as cflib does in its chunks.
    """

    type = Mem.TYPE_LIGHTHOUSE

    def __init__(self):
        self.geometries = [Geometry() for _ in range(MAX_STATIONS)]
        self.calibrations = [Calibration() for _ in range(MAX_STATIONS)]
        self.changed = 0  # bumped on every write, so the deck knows to reload

    @property
    def size(self) -> int:
        return memory_size(MAX_STATIONS)

    def _record(self, address: int, length: int):
        try:
            kind, station, offset = record_at(address)
        except LighthouseMemError:
            return None
        size = GEOMETRY_SIZE if kind == "geometry" else CALIBRATION_SIZE
        if length == 0 or offset + length > size:
            return None
        return kind, station, offset, size

    def _bytes(self, kind: str, station: int) -> bytearray:
        rec = self.geometries[station] if kind == "geometry" else self.calibrations[station]
        return bytearray(rec.to_bytes())

    def read(self, address: int, length: int) -> bytes | None:
        where = self._record(address, length)
        if where is None:
            return None
        kind, station, offset, _ = where
        return bytes(self._bytes(kind, station)[offset:offset + length])

    def write(self, address: int, data: bytes) -> bool:
        where = self._record(address, len(data))
        if where is None:
            return False
        kind, station, offset, size = where
        raw = self._bytes(kind, station)
        raw[offset:offset + len(data)] = data
        if offset + len(data) < size:
            raw[size - 1] = 0  # not valid until the write that carries the valid byte
        if kind == "geometry":
            self.geometries[station] = Geometry.from_bytes(bytes(raw))
        else:
            self.calibrations[station] = Calibration.from_bytes(bytes(raw))
        self.changed += 1
        return True

    def clear(self) -> None:
        self.__init__()

    def load(self, geometries: dict[int, Geometry], calibrations: dict[int, Calibration]) -> None:
        for sid, g in geometries.items():
            self.write(geometry_address(sid), g.to_bytes())
        for sid, c in calibrations.items():
            self.write(calibration_address(sid), c.to_bytes())


class UsdMemory:
    """The last log file closed since boot; readable only while logging is off."""

    type = Mem.TYPE_USD

    def __init__(self, deck):
        self.deck = deck

    @property
    def size(self) -> int:
        return 0 if self.deck.logging else len(self.deck.last_closed)

    def read(self, address: int, length: int) -> bytes | None:
        data = self.deck.last_closed
        if self.deck.logging or address + length > len(data):
            return None
        return data[address:address + length]

    def write(self, address: int, data: bytes) -> bool:
        return False


class MocapMemory:
    """The simulated motion capture of the last LED-lit stretch, as ``mocapNN.npy`` bytes.

    Not a Crazyflie memory: the mock's window into its simulated room, so that
    ``lhlink session --mocap auto`` can bring the ground truth home over the
    same link as the log. A real Crazyflie has no memory of this type.
    """

    type = Mem.TYPE_SIM_MOCAP

    def __init__(self):
        self.data = b""

    @property
    def size(self) -> int:
        return len(self.data)

    def read(self, address: int, length: int) -> bytes | None:
        if address + length > len(self.data):
            return None
        return self.data[address:address + length]

    def write(self, address: int, data: bytes) -> bool:
        return False
