"""Ports 15 and 13: link control (null, echo, source) and the platform's version queries."""
from __future__ import annotations

from lhlink.protocol.crtp import LinkCtrl, Packet, Platform, Port

PROTOCOL_VERSION = 10
"""CRTP protocol version reported: TOC v2, go_to with the linear flag, v1 extended types."""
FIRMWARE = b"lhlink-mock"


def handle_linkctrl(pk: Packet) -> list[Packet]:
    if pk.channel == LinkCtrl.NULL:
        return [Packet(Port.LINKCTRL, LinkCtrl.NULL)]
    if pk.channel == LinkCtrl.ECHO:
        return [pk]
    if pk.channel == LinkCtrl.SOURCE:
        return [Packet(Port.LINKCTRL, LinkCtrl.SOURCE, LinkCtrl.SOURCE_NAME)]
    return []


def handle_platform(pk: Packet) -> list[Packet]:
    if pk.channel != Platform.VERSION or not pk.data:
        return []
    if pk.data[0] == Platform.VERSION_GET_PROTOCOL:
        return [Packet(Port.PLATFORM, Platform.VERSION, bytes([0, PROTOCOL_VERSION]))]
    if pk.data[0] == Platform.VERSION_GET_FIRMWARE:
        return [Packet(Port.PLATFORM, Platform.VERSION, bytes([1]) + FIRMWARE)]
    return []


def console_lines(text: str) -> list[Packet]:
    """Console output, split into packets as the firmware's console does."""
    raw = text.encode()
    return [Packet(Port.CONSOLE, 0, raw[i:i + 30]) for i in range(0, len(raw), 30)]
