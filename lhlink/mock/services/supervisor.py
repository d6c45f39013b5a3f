"""Port 9: the supervisor's state queries and commands (``crtp_supervisor.c``, protocol 12)."""
from __future__ import annotations

import struct

from lhlink.protocol.crtp import Packet, Port

CH_INFO, CH_COMMAND = 0, 1
ARM, RECOVER, EMERGENCY_STOP, EMERGENCY_STOP_WATCHDOG = 1, 2, 3, 4
GET_STATE_BITFIELD = 0x0C
RESPONSE = 0x80


def handle(supervisor, pk: Packet, t_s: float) -> list[Packet]:
    if not pk.data:
        return []
    cmd = pk.data[0]
    if pk.channel == CH_INFO:
        if cmd == GET_STATE_BITFIELD:
            return [Packet(Port.SUPERVISOR, CH_INFO, bytes([RESPONSE | cmd])
                           + struct.pack("<H", supervisor.info))]
        if 1 <= cmd <= 0x0B:  # one bit of the bitfield each: can be armed ... HL disabled
            return [Packet(Port.SUPERVISOR, CH_INFO, bytes([RESPONSE | cmd,
                                                            (supervisor.info >> (cmd - 1)) & 1]))]
        return []
    if pk.channel != CH_COMMAND:
        return []
    if cmd == EMERGENCY_STOP:
        supervisor.emergency_stop = True
    elif cmd == EMERGENCY_STOP_WATCHDOG:
        supervisor.emergency_watchdog_s = t_s
    elif cmd == ARM and len(pk.data) >= 2:
        ok = supervisor.request_arming(bool(pk.data[1]))
        return [Packet(Port.SUPERVISOR, CH_COMMAND, bytes([RESPONSE | cmd, ok, supervisor.armed]))]
    elif cmd == RECOVER:
        ok = supervisor.request_crash_recovery(True)
        return [Packet(Port.SUPERVISOR, CH_COMMAND,
                       bytes([RESPONSE | cmd, ok, not supervisor.crashed]))]
    return []
