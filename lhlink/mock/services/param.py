"""Port 2: parameter TOC, reads and writes (TOC v2 ids)."""
from __future__ import annotations

import errno
import struct

from lhlink.protocol.crtp import Packet, Param, Port

from ..variables import Registry
from . import toc


def handle(params: Registry, pk: Packet) -> list[Packet]:
    if pk.channel == Param.TOC:
        return toc.handle(Port.PARAM, params, pk.data)
    if len(pk.data) < 2:
        return []
    index = struct.unpack_from("<H", pk.data)[0]
    var = params.items[index] if index < len(params.items) else None
    if pk.channel == Param.READ:
        if var is None:
            return [Packet(Port.PARAM, Param.READ, pk.data[:2] + bytes([errno.ENOENT]))]
        return [Packet(Port.PARAM, Param.READ, pk.data[:2] + b"\0" + var.pack())]
    if pk.channel == Param.WRITE:
        if var is None:
            return []
        if not var.read_only and len(pk.data) >= 2 + var.size:
            var.set(var.unpack(pk.data[2:]))
        # the firmware answers with the id and the value now held
        return [Packet(Port.PARAM, Param.WRITE, pk.data[:2] + var.pack())]
    if pk.channel == Param.MISC and pk.data[0] == Param.MISC_GET_EXTENDED_TYPE and len(pk.data) >= 3:
        return [Packet(Port.PARAM, Param.MISC, pk.data[:3] + b"\0")]
    return []
