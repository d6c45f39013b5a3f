"""The Crazyflie's memories, with the firmware's access rules.

The Lighthouse memory (0x14), the uSD log file (0x16), the trajectory memory
(0x12), the memory tester (0x15), the attached decks' 1-wire memories (0x01)
and the deck memory (0x19), the EEPROM's config block (0x00), and the mock's
own motion-capture window (0xF0).
"""
from __future__ import annotations

import struct

from lhlink.protocol.crtp import Mem
from lhlink.protocol.lighthouse_mem import (CALIBRATION_SIZE, DEFAULT_STATIONS, GEOMETRY_SIZE,
                                            Calibration, Geometry, calibration_address,
                                            geometry_address, memory_size, record_at)
from lhlink.protocol.errors import LighthouseMemError


class LighthouseMemory:
    """Geometry and calibration records of the build's ``stations``
    (``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``); the deck reads them on every estimate.

    A read or write must stay inside one record of one of those stations
    (lighthouse_position_est.c ``handleMemRead``/``handleMemWrite``: a station past them
    fails, which cflib's ``LighthouseMemHelper`` takes for "not supported by the firmware").
    A write that does not carry the valid byte (the record's last) marks the record invalid,
    so a record is valid only once it has been written whole, as cflib does in its chunks.
    """

    type = Mem.TYPE_LIGHTHOUSE

    def __init__(self, stations: int = DEFAULT_STATIONS):
        self.stations = stations
        self.geometries = [Geometry() for _ in range(stations)]
        self.calibrations = [Calibration() for _ in range(stations)]
        self.changed = 0  # bumped on every write, so the deck knows to reload

    @property
    def size(self) -> int:
        return memory_size(self.stations)

    def _record(self, address: int, length: int):
        try:
            kind, station, offset = record_at(address)
        except LighthouseMemError:
            return None
        if station >= self.stations:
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
        self.__init__(self.stations)

    def load(self, geometries: dict[int, Geometry], calibrations: dict[int, Calibration]) -> None:
        """Records as the firmware sets them from its storage; a station past ``stations``
        is ignored, as lighthouse_storage.c's loops end there."""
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


class TesterMemory:
    """The memory tester (0x15): reads give the address's low byte, writes are checked against it.

    ``memTst.errCntW`` counts the writes that carried other bytes; writing
    ``memTst.resetW`` 1 zeroes the count at the next write, as the firmware does.
    """

    type = Mem.TYPE_MEMORY_TESTER
    size = 0x1000

    def __init__(self):
        self.error_count = 0
        self.reset_requested = 0

    def read(self, address: int, length: int) -> bytes:
        return bytes((address + i) & 0xFF for i in range(length))

    def write(self, address: int, data: bytes) -> bool:
        if self.reset_requested:
            self.reset_requested, self.error_count = 0, 0
        if any(b != (address + i) & 0xFF for i, b in enumerate(data)):
            self.error_count += 1
        return True


class TrajectoryMemory:
    """The high-level commander's trajectory memory (0x12), where poly4d pieces are uploaded."""

    type = Mem.TYPE_TRAJECTORY

    def __init__(self, planner):
        self.planner = planner

    @property
    def size(self) -> int:
        return len(self.planner.memory)

    def read(self, address: int, length: int) -> bytes | None:
        if address + length > self.size:
            return None
        return bytes(self.planner.memory[address:address + length])

    def write(self, address: int, data: bytes) -> bool:
        return self.planner.write_memory(address, data)


ONE_WIRE_SIZE = 112


def one_wire_image(vid: int, pid: int, name: str, revision: str = "C") -> bytes:
    """A deck's 1-wire memory as cflib's ``OWElement`` parses it: header, elements, CRCs."""
    import zlib
    header = struct.pack("<BIBB", 0xEB, 0, vid, pid)
    header += bytes([zlib.crc32(header) & 0xFF])
    elements = b""
    for key, text in ((2, revision), (1, name)):
        elements += bytes([key, len(text)]) + text.encode("latin-1")
    body = bytes([0x00, len(elements)]) + elements
    body += bytes([zlib.crc32(body) & 0xFF])
    return (header + body).ljust(ONE_WIRE_SIZE, b"\xff")


class OneWireMemory:
    """One attached deck's 1-wire memory (0x01): how cflib and cfclient learn which decks are on."""

    type = Mem.TYPE_ONE_WIRE
    size = ONE_WIRE_SIZE

    def __init__(self, vid: int, pid: int, name: str, serial: bytes):
        self.image = bytearray(one_wire_image(vid, pid, name))
        self.address = serial  # the 1-wire chip's 8-byte id, in the memory's details

    def read(self, address: int, length: int) -> bytes | None:
        if address + length > self.size:
            return None
        return bytes(self.image[address:address + length])

    def write(self, address: int, data: bytes) -> bool:
        return False  # the decks' memories are written at the factory


DECK_MEM_MAX_SIZE = 0x10000000
DECK_MAX_COUNT = 4
DECK_MEMORY_VERSION = 3
DECK_INFO_SIZE = 0x20


class DeckMemory:
    """The deck memory (0x19): per deck, what its own memory (firmware, FPGA bitstream) supports."""

    type = Mem.TYPE_DECK
    size = DECK_MEM_MAX_SIZE * (DECK_MAX_COUNT + 1)

    def __init__(self, decks: list[tuple[str, int]]):
        """``decks``: (driver name, capability bits) per attached deck, in stack order; 0 bits
        for a deck without a memory of its own."""
        info = bytearray([DECK_MEMORY_VERSION]) + bytes(2 * DECK_MAX_COUNT * DECK_INFO_SIZE)
        for k, (name, bits) in enumerate(decks):
            if not bits:
                continue
            at = 1 + 2 * k * DECK_INFO_SIZE
            base = (2 * k + 1) * DECK_MEM_MAX_SIZE
            info[at] = bits
            info[at + 0x0A:at + 0x0E] = struct.pack("<I", base)
            info[at + 0x0E:at + 0x0E + len(name)] = name.encode()
        self.info = bytes(info)

    def read(self, address: int, length: int) -> bytes | None:
        if address + length <= len(self.info):
            return self.info[address:address + length]
        if address >= DECK_MEM_MAX_SIZE:
            return bytes(length)  # a deck's own memory: erased
        return bytes(length) if address + length <= DECK_MEM_MAX_SIZE else None

    def write(self, address: int, data: bytes) -> bool:
        return address >= 0x1000  # the command section and deck memories accept writes


EEPROM_SIZE = 8192


def eeprom_image(channel: int = 80, speed: int = 2, address: int = 0xE7E7E7E7E7) -> bytes:
    """The config block at the start of the EEPROM (version 1), as cflib's ``I2CElement`` reads it."""
    block = b"0xBC" + struct.pack("<BBBffBI", 1, channel, speed, 0.0, 0.0, address >> 32,
                                  address & 0xFFFFFFFF)
    return block + bytes([sum(block) % 256])


class EepromMemory:
    """The EEPROM (0x00): its config block holds the radio channel, data rate and address.

    Written blocks are kept in the Crazyflie's storage, so a mock restarted on
    the same state folder listens where it was told to.
    """

    type = Mem.TYPE_EEPROM
    size = EEPROM_SIZE
    KEY = "eeprom/config"

    def __init__(self, storage):
        self.storage = storage
        self.image = bytearray(bytes(EEPROM_SIZE))
        stored = storage.get(self.KEY)
        block = stored if stored is not None else eeprom_image()
        self.image[:len(block)] = block

    def read(self, address: int, length: int) -> bytes | None:
        if address + length > self.size:
            return None
        return bytes(self.image[address:address + length])

    def write(self, address: int, data: bytes) -> bool:
        if address + len(data) > self.size:
            return False
        self.image[address:address + len(data)] = data
        self.storage.store(self.KEY, bytes(self.image[:21]))
        return True

    def radio(self) -> tuple[int, int, int]:
        """(channel, data rate 0/1/2 = 250K/1M/2M, address) from the config block."""
        _, channel, speed, _, _, upper, lower = struct.unpack_from("<BBBffBI", self.image, 4)
        return channel, speed, upper << 32 | lower
