"""Parameters and log variables: typed, named values with the TOC entries cflib downloads."""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Callable

from lhlink.protocol.crtp import Log, Param

STRUCT = {"uint8_t": "<B", "uint16_t": "<H", "uint32_t": "<I", "uint64_t": "<Q", "int8_t": "<b",
          "int16_t": "<h", "int32_t": "<i", "int64_t": "<q", "FP16": "<e", "float": "<f",
          "double": "<d"}
USD_LETTER = {"uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I",
              "int32_t": "i", "float": "f", "FP16": "e"}
"""The uSD log's type letter for a variable of each C type."""


@dataclass
class Variable:
    group: str
    name: str
    ctype: str
    get: Callable[[], float | int]
    set: Callable[[float | int], None] | None = None  # None: read-only

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"

    @property
    def read_only(self) -> bool:
        return self.set is None

    def pack(self, value=None) -> bytes:
        value = self.get() if value is None else value
        fmt = STRUCT[self.ctype]
        if fmt[-1] in "efd":
            return struct.pack(fmt, float(value))
        return struct.pack(fmt, int(value))

    def unpack(self, data: bytes):
        return struct.unpack(STRUCT[self.ctype], data[:struct.calcsize(STRUCT[self.ctype])])[0]

    @property
    def size(self) -> int:
        return struct.calcsize(STRUCT[self.ctype])


@dataclass
class Registry:
    """An ordered table of variables: its index is the TOC id cflib uses."""

    kind: str  # "param" or "log"
    items: list[Variable] = field(default_factory=list)

    def add(self, group: str, name: str, ctype: str, get, set=None) -> Variable:
        var = Variable(group, name, ctype, get, set)
        self.items.append(var)
        return var

    def by_name(self, full_name: str) -> Variable | None:
        return next((v for v in self.items if v.full_name == full_name), None)

    def toc_entry(self, index: int) -> bytes:
        var = self.items[index]
        if self.kind == "param":
            type_byte = Param.TYPES[var.ctype] | (Param.READ_ONLY if var.read_only else 0)
        else:
            type_byte = Log.TYPES[var.ctype]
        return bytes([type_byte]) + var.group.encode() + b"\0" + var.name.encode() + b"\0"

    @property
    def crc(self) -> int:
        """Changes whenever the table does, so cflib's TOC cache is keyed correctly."""
        crc = 0
        for i in range(len(self.items)):
            crc = zlib.crc32(self.toc_entry(i), crc)
        return crc
