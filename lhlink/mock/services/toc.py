"""The TOC sub-protocol (v1 and v2) that both the param and log ports speak on channel 0."""
from __future__ import annotations

import struct

from lhlink.protocol.crtp import Packet, Toc

from ..variables import Registry

LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128


def handle(port: int, registry: Registry, data: bytes) -> list[Packet]:
    if not data:
        return []
    cmd, n = data[0], len(registry.items)
    if cmd == Toc.INFO_V2:
        extra = bytes([LOG_MAX_BLOCKS, LOG_MAX_OPS]) if registry.kind == "log" else b""
        return [Packet(port, Toc.CHANNEL, struct.pack("<BHI", cmd, n, registry.crc) + extra)]
    if cmd == Toc.INFO_V1:
        return [Packet(port, Toc.CHANNEL, struct.pack("<BBI", cmd, min(n, 255), registry.crc))]
    if cmd == Toc.ITEM_V2 and len(data) >= 3:
        index = struct.unpack_from("<H", data, 1)[0]
        if index < n:
            return [Packet(port, Toc.CHANNEL, data[:3] + registry.toc_entry(index))]
        return [Packet(port, Toc.CHANNEL, bytes([cmd]))]  # out of range: the command alone
    if cmd == Toc.ITEM_V1 and len(data) >= 2 and data[1] < n:
        return [Packet(port, Toc.CHANNEL, data[:2] + registry.toc_entry(data[1]))]
    return []
