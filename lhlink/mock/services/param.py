"""Port 2: parameters as the firmware's ``param_logic.c`` answers them.

TOC (v1 and v2), read, write (a read-only parameter's write gets no answer;
an unknown id gets ``PARAM_NOT_FOUND``), and the misc channel: set by name,
extended type (v1 and v2), default value (v1 and v2), and persistent
parameters (store, get state with default and stored value, clear), kept
in the Crazyflie's storage under ``prm/group.name``.
"""
from __future__ import annotations

import errno
import struct

from lhlink.protocol.crtp import Packet, Param, Port

from ..storage import Storage
from ..variables import EXTENDED_PERSISTENT, Registry, Variable, c_pack
from . import toc

PARAM_NOT_FOUND = 2
PERSISTENT_NOT_STORED, PERSISTENT_STORED = 0, 1
(SET_BY_NAME, VALUE_UPDATED, GET_EXTENDED_TYPE, PERSISTENT_STORE, PERSISTENT_GET_STATE,
 PERSISTENT_CLEAR, GET_DEFAULT_VALUE, GET_EXTENDED_TYPE_V2, GET_DEFAULT_VALUE_V2) = range(9)
STORAGE_PREFIX = "prm/"


class ParamService:
    def __init__(self, params: Registry, storage: Storage):
        self.params = params
        self.storage = storage

    def load_persisted(self) -> int:
        """At boot: every stored persistent parameter takes its stored value. Returns how many."""
        n = 0
        for key in self.storage.keys(STORAGE_PREFIX):
            var = self.params.by_name(key[len(STORAGE_PREFIX):])
            if var is not None and var.entry.persistent:
                var.set(var.unpack(self.storage.get(key)))
                n += 1
        return n

    def handle(self, pk: Packet) -> list[Packet]:
        if pk.channel == Param.TOC:
            return toc.handle(Port.PARAM, self.params, pk.data)
        if pk.channel == Param.MISC:
            return self._misc(pk.data)
        if len(pk.data) < 2:
            return []
        index = struct.unpack_from("<H", pk.data)[0]
        var = self._var(index)
        if pk.channel == Param.READ:
            if var is None:
                return [Packet(Port.PARAM, Param.READ, pk.data[:2] + bytes([errno.ENOENT]))]
            return [Packet(Port.PARAM, Param.READ, pk.data[:2] + b"\0" + var.pack())]
        if pk.channel == Param.WRITE:
            if var is None:
                return [Packet(Port.PARAM, Param.WRITE, pk.data[:2] + bytes([PARAM_NOT_FOUND]))]
            if var.read_only or len(pk.data) < 2 + var.size:
                return []  # the firmware ignores it and says nothing
            var.set(var.unpack(pk.data[2:]))
            return [Packet(Port.PARAM, Param.WRITE, pk.data[:2 + var.size])]
        return []

    def _var(self, index: int) -> Variable | None:
        return self.params.items[index] if index < len(self.params.items) else None

    def _misc(self, d: bytes) -> list[Packet]:
        if not d:
            return []
        cmd = d[0]
        if cmd == SET_BY_NAME:
            return self._set_by_name(d)
        if len(d) < 3:
            return []
        head = d[:3]
        var = self._var(struct.unpack_from("<H", d, 1)[0])

        def reply(body: bytes) -> list[Packet]:
            return [Packet(Port.PARAM, Param.MISC, head + body)]

        if cmd in (GET_EXTENDED_TYPE, GET_EXTENDED_TYPE_V2):
            if var is None or not var.entry.persistent:
                return reply(bytes([PARAM_NOT_FOUND if cmd == GET_EXTENDED_TYPE else errno.ENOENT]))
            return reply(bytes([EXTENDED_PERSISTENT]) if cmd == GET_EXTENDED_TYPE
                         else bytes([0, EXTENDED_PERSISTENT]))
        if cmd in (GET_DEFAULT_VALUE, GET_DEFAULT_VALUE_V2):
            if var is None or var.read_only:
                return reply(bytes([PARAM_NOT_FOUND if cmd == GET_DEFAULT_VALUE else errno.ENOENT]))
            default = c_pack(var.default, var.ctype)
            return reply(default if cmd == GET_DEFAULT_VALUE else b"\0" + default)
        if var is None:
            return reply(bytes([PARAM_NOT_FOUND if cmd == PERSISTENT_GET_STATE else errno.ENOENT]))
        key = STORAGE_PREFIX + var.full_name
        if cmd == PERSISTENT_STORE:
            ok = var.entry.persistent and self.storage.store(key, var.pack())
            return reply(bytes([0 if ok else errno.ENOENT]))
        if cmd == PERSISTENT_GET_STATE:
            stored = self.storage.get(key)
            state = PERSISTENT_STORED if stored is not None else PERSISTENT_NOT_STORED
            return reply(bytes([state]) + c_pack(var.default, var.ctype) + (stored or b""))
        if cmd == PERSISTENT_CLEAR:
            self.storage.delete(key)
            return reply(b"\0")  # the firmware's storageDelete succeeds for an absent key too
        return []

    def _set_by_name(self, d: bytes) -> list[Packet]:
        if d.count(b"\0", 1) < 2:
            return []
        group_end = d.index(b"\0", 1)
        name_end = d.index(b"\0", group_end + 1)
        if name_end + 1 >= len(d):
            return []
        group, name = d[1:group_end].decode("latin-1"), d[group_end + 1:name_end].decode("latin-1")
        type_byte, value = d[name_end + 1], d[name_end + 2:]
        var = self.params.by_name(f"{group}.{name}")
        if var is None:
            error = errno.ENOENT
        elif type_byte != Param.TYPES[var.ctype]:
            error = errno.EINVAL
        elif var.read_only:
            error = errno.EACCES
        elif len(value) < var.size:
            error = errno.EINVAL
        else:
            var.set(var.unpack(value))
            error = 0
        return [Packet(Port.PARAM, Param.MISC, d[:name_end + 1] + bytes([error]))]

    @staticmethod
    def value_updated(params: Registry, var: Variable) -> Packet:
        """The packet the firmware sends when it changes a parameter itself (cflib updates its cache)."""
        index = params.items.index(var)
        return Packet(Port.PARAM, Param.MISC, bytes([VALUE_UPDATED]) + struct.pack("<H", index)
                      + var.pack())
