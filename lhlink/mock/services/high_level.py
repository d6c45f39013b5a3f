"""Port 8: the high-level commander's commands (``crtp_commander_high_level.c``).

Each command applies when its group mask is 0 (all) or shares a bit with
``hlCommander.groupmask``; a malformed packet is dropped. Spiral and the
velocity variants of takeoff and land are not simulated.
"""
from __future__ import annotations

import struct

from lhlink.protocol.crtp import HighLevel

FORMATS = {  # command -> struct of the whole packet
    HighLevel.SET_GROUP_MASK: "<BB", HighLevel.STOP: "<BB",
    HighLevel.TAKEOFF_2: "<BBff?f", HighLevel.LAND_2: "<BBff?f",
    HighLevel.GO_TO: "<BBBfffff", HighLevel.GO_TO_2: "<BBBBfffff",
    HighLevel.START_TRAJECTORY: "<BBBBBf", HighLevel.START_TRAJECTORY_2: "<BBBBBBf",
    HighLevel.DEFINE_TRAJECTORY: "<BBBBIB",
}


def handle(planner, data: bytes, t_s: float) -> None:
    if not data or data[0] not in FORMATS or len(data) != struct.calcsize(FORMATS[data[0]]):
        return
    cmd, *v = struct.unpack(FORMATS[data[0]], data)
    if cmd == HighLevel.SET_GROUP_MASK:
        planner.group_mask = v[0]
        return
    if cmd == HighLevel.DEFINE_TRAJECTORY:
        trajectory_id, _, kind, offset, n_pieces = v
        planner.define(trajectory_id, kind, offset, n_pieces)
        return
    if not planner.in_group(v[0]):
        return
    if cmd == HighLevel.STOP:
        planner.stop()
    elif cmd == HighLevel.TAKEOFF_2:
        _, height, yaw, use_current_yaw, duration = v
        planner.takeoff(t_s, height, yaw, use_current_yaw, duration)
    elif cmd == HighLevel.LAND_2:
        _, height, yaw, use_current_yaw, duration = v
        planner.land(t_s, height, yaw, use_current_yaw, duration)
    elif cmd == HighLevel.GO_TO:
        _, relative, x, y, z, yaw, duration = v
        planner.go_to(t_s, relative, False, [x, y, z], yaw, duration)
    elif cmd == HighLevel.GO_TO_2:
        _, relative, linear, x, y, z, yaw, duration = v
        planner.go_to(t_s, relative, linear, [x, y, z], yaw, duration)
    elif cmd == HighLevel.START_TRAJECTORY:
        _, relative, reversed_, trajectory_id, timescale = v
        planner.start(t_s, trajectory_id, timescale, relative, False, reversed_)
    elif cmd == HighLevel.START_TRAJECTORY_2:
        _, relative, relative_yaw, reversed_, trajectory_id, timescale = v
        planner.start(t_s, trajectory_id, timescale, relative, relative_yaw, reversed_)
