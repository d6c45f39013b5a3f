"""The firmware's parameters and log variables, served generically from its table.

Every entry of :func:`lhlink.protocol.firmware.toc` (firmware 2026.08 as a
Crazyflie 2.1 presents it) becomes a :class:`Variable` with the table's C
type and flags. Its value is what the simulation computes where a binding
says so (``Registry.bind``), else a stored value that starts at the
firmware's default (``firmware_defaults.csv``, read from the firmware's
sources by ``tools/firmware_defaults.py``) and is written as the flags allow.
Values cross the link with C's conversions, as the firmware's memcpy and
casts make them.
"""
from __future__ import annotations

import csv
import io
import math
import struct
import zlib
from dataclasses import dataclass, field
from importlib import resources
from typing import Callable

import numpy as np

from lhlink.protocol.crtp import Log, Param
from lhlink.protocol.firmware import TocEntry, toc

STRUCT = {"uint8_t": "<B", "uint16_t": "<H", "uint32_t": "<I", "uint64_t": "<Q", "int8_t": "<b",
          "int16_t": "<h", "int32_t": "<i", "int64_t": "<q", "FP16": "<e", "float": "<f",
          "double": "<d"}
USD_LETTER = {"uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I",
              "int32_t": "i", "float": "f", "FP16": "e"}
"""The uSD log's type letter for a variable of each C type."""
_BITS = {"uint8_t": 8, "int8_t": 8, "uint16_t": 16, "int16_t": 16, "uint32_t": 32, "int32_t": 32,
         "uint64_t": 64, "int64_t": 64}
PARAM_EXTENDED, PARAM_CORE = 0x10, 0x20
EXTENDED_PERSISTENT = 1


def c_int(value: float) -> int:
    """A float converted to int32 as the Crazyflie's FPU does (VCVT): toward zero, saturating,
    NaN to 0."""
    v = float(value)
    if math.isnan(v):
        return 0
    if v >= 2 ** 31:
        return 2 ** 31 - 1
    if v <= -2 ** 31:
        return -2 ** 31
    return int(v)


def c_pack(value, ctype: str) -> bytes:
    """``value`` written as ``ctype`` with C's conversions (a float stands for a C float).

    An integer type keeps the low bytes of the int32 the value converts to (a
    wider value wraps, as the firmware's memcpy of the first bytes does); a
    float type takes the value; FP16 overflows to infinity, as ``single2half``.
    """
    fmt = STRUCT[ctype]
    if fmt[-1] in "fde":
        v = float(value)
        if fmt[-1] == "e":
            return np.float16(v).tobytes()
        if fmt[-1] == "f" and math.isfinite(v) and abs(v) > 3.4028234663852886e+38:
            v = math.copysign(math.inf, v)  # a double too large for a float becomes infinite
        return struct.pack(fmt, v)
    vi = c_int(value) if isinstance(value, (float, np.floating)) else int(value)
    bits = _BITS[ctype]
    return (vi & (2 ** bits - 1)).to_bytes(bits // 8, "little")


@dataclass
class Variable:
    """One parameter or log variable: its table entry, its value, and how the simulation binds it."""

    entry: TocEntry
    default: float | int = 0
    value: float | int = 0
    getter: Callable[[], float | int] | None = None
    setter: Callable[[float | int], None] | None = None  # called with each accepted write

    @property
    def group(self) -> str:
        return self.entry.group

    @property
    def name(self) -> str:
        return self.entry.name

    @property
    def ctype(self) -> str:
        return self.entry.ctype

    @property
    def full_name(self) -> str:
        return self.entry.full_name

    @property
    def read_only(self) -> bool:
        return self.entry.read_only

    @property
    def size(self) -> int:
        return struct.calcsize(STRUCT[self.ctype])

    def get(self):
        return self.getter() if self.getter else self.value

    def set(self, value) -> None:
        """Store a value (already of this variable's type) and tell the simulation."""
        self.value = value
        if self.setter:
            self.setter(value)

    def pack(self, value=None) -> bytes:
        return c_pack(self.get() if value is None else value, self.ctype)

    def unpack(self, data: bytes):
        return struct.unpack(STRUCT[self.ctype], bytes(data[:self.size]))[0]


@dataclass
class Registry:
    """An ordered table of variables: its index is the TOC id cflib uses."""

    kind: str  # "param" or "log"
    items: list[Variable] = field(default_factory=list)

    def __post_init__(self):
        self._by_name = {v.full_name: v for v in self.items}
        self._crc = None

    @classmethod
    def firmware(cls, kind: str) -> "Registry":
        """Every entry of the firmware's table of this kind, at its default value."""
        defaults = _defaults() if kind == "param" else {}
        items = []
        for entry in toc(kind):
            default = defaults.get(entry.full_name, 0)
            if entry.ctype not in ("float", "double"):
                default = int(default)
            items.append(Variable(entry, default, default))
        return cls(kind, items)

    def add(self, entry: TocEntry, getter=None, setter=None) -> Variable:
        """A variable of the mock's own (not in the firmware's table)."""
        var = Variable(entry, 0, 0, getter, setter)
        self.items.append(var)
        self._by_name[var.full_name] = var
        self._crc = None
        return var

    def bind(self, full_name: str, get=None, set=None) -> Variable:
        """Let the simulation compute (``get``) or hear about (``set``) a variable of the table."""
        var = self._by_name.get(full_name)
        if var is None:
            raise KeyError(f"{full_name} is not in the firmware's {self.kind} table")
        var.getter, var.setter = get or var.getter, set or var.setter
        return var

    def by_name(self, full_name: str) -> Variable | None:
        return self._by_name.get(full_name)

    def index_of(self, full_name: str) -> int:
        return self.items.index(self._by_name[full_name])

    def toc_entry(self, index: int) -> bytes:
        var = self.items[index]
        if self.kind == "param":
            e = var.entry
            type_byte = (Param.TYPES[var.ctype] | (Param.READ_ONLY if e.read_only else 0)
                         | (PARAM_EXTENDED if e.persistent else 0) | (PARAM_CORE if e.core else 0))
        else:
            type_byte = Log.TYPES[var.ctype]  # the log TOC carries the type bits only
        return bytes([type_byte]) + var.group.encode() + b"\0" + var.name.encode() + b"\0"

    @property
    def crc(self) -> int:
        """Changes whenever the table does, so cflib's TOC cache is keyed correctly."""
        if self._crc is None:
            crc = 0
            for i in range(len(self.items)):
                crc = zlib.crc32(self.toc_entry(i), crc)
            self._crc = crc
        return self._crc


def _defaults() -> dict[str, float]:
    text = resources.files(__package__).joinpath("firmware_defaults.csv").read_text()
    return {f"{r['group']}.{r['name']}": float(r["default"]) if r["default"] else 0.0
            for r in csv.DictReader(io.StringIO(text))}
