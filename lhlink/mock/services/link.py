"""Ports 15 and 13: link control, the radio chip's own commands, the platform and its versions.

Link control answers echo and source. A null-channel packet
whose payload starts 0xFE or 0xFF is for the nRF51 radio chip or its
bootloader (what cflib's ``PowerSwitch`` and ``Bootloader`` send): power the
STM32 off and on, everything off, reboot to firmware or bootloader, and the
bootloader's info query. The platform port reports protocol version 12, the
firmware build's version tag and the device type, and takes the platform commands.
"""
from __future__ import annotations

import struct

from lhlink.protocol.crtp import LinkCtrl, Packet, Platform, Port

PROTOCOL_VERSION = 12
"""CRTP protocol of firmware 2026.08 (supervisor port, unambiguous v2 parameter replies)."""
DEVICE_TYPE = "CF21"
NRF51, STM32 = 0xFE, 0xFF
ALL_OFF, SYS_OFF, SYS_ON, RESET_INIT, RESET = 0x01, 0x02, 0x03, 0xFF, 0xF0
BOOTLOADER_GET_INFO = 0x10
BOOTLOADER_PROTOCOL = 0x10  # CF2 bootloader


def handle_linkctrl(pk: Packet) -> list[Packet]:
    """``crtpservice.c``: echo and source are answered; the null packet (a radio's poll) is not."""
    if pk.channel == LinkCtrl.ECHO:
        return [pk] if len(pk.data) <= 30 else []
    if pk.channel == LinkCtrl.SOURCE:
        return [Packet(Port.LINKCTRL, LinkCtrl.SOURCE, LinkCtrl.SOURCE_NAME)]
    return []


def radio_command(pk: Packet) -> tuple[int, int, bytes] | None:
    """``(target, command, arguments)`` of a packet for the radio chip or bootloader, else None."""
    if pk.port == Port.LINKCTRL and pk.channel == LinkCtrl.NULL and len(pk.data) >= 2 \
            and pk.data[0] in (NRF51, STM32):
        return pk.data[0], pk.data[1], bytes(pk.data[2:])
    return None


def radio_reply(target: int, command: int, payload: bytes = b"") -> Packet:
    return Packet(Port.LINKCTRL, LinkCtrl.NULL, bytes([target, command]) + payload)


def bootloader_info(target: int, cpu_id: bytes) -> Packet:
    """The bootloader's answer to get-info: page geometry, CPU id, protocol, version."""
    pages = (1024, 10, 128, 88) if target == STM32 else (1024, 10, 232, 88)
    body = struct.pack("<HHHH", *pages) + cpu_id[:12].ljust(12, b"\0")
    body += bytes([BOOTLOADER_PROTOCOL]) + struct.pack("<HBB", 2026, 8, 0)
    return radio_reply(target, BOOTLOADER_GET_INFO, body)


def version_reply(command: int, text: str) -> Packet:
    """``platformservice.c``, ``versionCommandProcess``: the command, then the text as strncpy
    leaves it in a 30-byte packet (no terminator, at most 29 characters)."""
    return Packet(Port.PLATFORM, Platform.VERSION, bytes([command]) + text.encode()[:29])


def handle_platform(pk: Packet, supervisor, firmware_tag: str) -> list[Packet]:
    """The platform port; ``firmware_tag`` is the build's version tag (``V_STAG``)."""
    d = pk.data
    if not d:
        return []
    if pk.channel == Platform.VERSION:
        if d[0] == Platform.VERSION_GET_PROTOCOL:
            return [Packet(Port.PLATFORM, Platform.VERSION, bytes([0]) + struct.pack("<i", PROTOCOL_VERSION))]
        if d[0] == Platform.VERSION_GET_FIRMWARE:
            return [version_reply(d[0], firmware_tag)]
        if d[0] == Platform.VERSION_GET_DEVICE_TYPE:
            return [version_reply(d[0], DEVICE_TYPE)]
        return []
    if pk.channel == Platform.COMMAND:
        if d[0] == Platform.REQUEST_ARMING:  # deprecated path, still answered
            ok = supervisor.request_arming(bool(d[1])) if len(d) >= 2 else False
            return [Packet(Port.PLATFORM, Platform.COMMAND, bytes([d[0], ok, supervisor.armed]))]
        if d[0] == Platform.REQUEST_CRASH_RECOVERY:
            ok = supervisor.request_crash_recovery(True)
            return [Packet(Port.PLATFORM, Platform.COMMAND, bytes([d[0], ok, not supervisor.crashed]))]
        if d[0] == Platform.USER_NOTIFICATION:
            return [Packet(Port.PLATFORM, Platform.COMMAND, b"")]
        return [pk] if d[0] == Platform.SET_CONT_WAVE else []
    return []


def console_lines(text: str) -> list[Packet]:
    """Console output, split into packets as the firmware's console does."""
    raw = text.encode()
    return [Packet(Port.CONSOLE, 0, raw[i:i + 30]) for i in range(0, len(raw), 30)]
