"""Port 4: memory count, details, reads and writes, as the firmware's memory subsystem answers."""
from __future__ import annotations

import struct
from typing import Protocol

from lhlink.protocol.crtp import Mem, Packet, Port

EIO = 5


class Memory(Protocol):
    type: int

    @property
    def size(self) -> int: ...

    def read(self, address: int, length: int) -> bytes | None: ...

    def write(self, address: int, data: bytes) -> bool: ...


class MemoryService:
    def __init__(self, memories: list[Memory]):
        self.memories = memories

    def of_type(self, mem_type: int) -> tuple[int, Memory]:
        """The first memory of a type, and its id."""
        return next((i, m) for i, m in enumerate(self.memories) if m.type == mem_type)

    def handle(self, pk: Packet) -> list[Packet]:
        d = pk.data
        if pk.channel == Mem.INFO and d:
            if d[0] == Mem.INFO_COUNT:
                return [Packet(Port.MEM, Mem.INFO, bytes([Mem.INFO_COUNT, len(self.memories)]))]
            if d[0] == Mem.INFO_DETAILS and len(d) >= 2 and d[1] < len(self.memories):
                m = self.memories[d[1]]
                address = getattr(m, "address", bytes(8))  # a 1-wire memory's chip id
                body = struct.pack("<BBBI", Mem.INFO_DETAILS, d[1], m.type, m.size) + address
                return [Packet(Port.MEM, Mem.INFO, body)]
            if d[0] == Mem.INFO_DETAILS and len(d) >= 2:
                return [Packet(Port.MEM, Mem.INFO, bytes([Mem.INFO_DETAILS, d[1]]))]
            return []
        if len(d) < 5:
            return []
        mem_id, address = struct.unpack_from("<BI", d)
        memory = self.memories[mem_id] if mem_id < len(self.memories) else None
        if pk.channel == Mem.READ and len(d) >= 6:
            length = d[5]
            data = memory.read(address, length) if memory and length <= Mem.MAX_READ else None
            status = 0 if data is not None else EIO
            return [Packet(Port.MEM, Mem.READ, d[:5] + bytes([status]) + (data or b""))]
        if pk.channel == Mem.WRITE:
            ok = memory is not None and memory.write(address, bytes(d[5:]))
            return [Packet(Port.MEM, Mem.WRITE, d[:5] + bytes([0 if ok else EIO]))]
        return []
