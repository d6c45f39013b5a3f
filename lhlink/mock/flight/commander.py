"""The commander: one setpoint, the priority of whoever set it, and the CRTP setpoint decoders.

As the firmware's ``commander.c``: a setpoint is taken when its priority is
at least the current one; a low-level CRTP setpoint (priority 2) stops the
high-level planner, which publishes at priority 1; "notify setpoint stop"
relaxes the priority so the planner takes over again. Decoders follow
``crtp_commander_rpyt.c`` (port 3) and ``crtp_commander_generic.c`` (port 7);
a packet whose length the firmware would assert on is dropped.
"""
from __future__ import annotations

import math
import struct

from .setpoint import ABS, VELOCITY, Setpoint

PRIORITY_DISABLE, PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 0, 1, 2
MIN_THRUST, MAX_THRUST = 1000, 60000  # crtp_commander_rpyt.c
GENERIC_SETPOINT, GENERIC_META = 0, 1  # port 7 channels
META_NOTIFY_SETPOINT_STOP = 0


class Commander:
    def __init__(self, planner, flightmode):
        self.setpoint = Setpoint()
        self.priority = PRIORITY_DISABLE
        self.planner = planner
        self.flightmode = flightmode  # name -> current value of the flightmode.* parameters
        self._thrust_locked = True

    def set(self, setpoint: Setpoint, priority: int, t_s: float) -> None:
        if priority >= self.priority:
            setpoint.timestamp_s = t_s
            self.setpoint = setpoint
            self.priority = priority
            if priority > PRIORITY_HIGHLEVEL:
                self.planner.stop()  # it forgets its state; notify-stop hands control back

    def relax(self, state) -> None:
        """Notify setpoint stop: the planner plans from where the Crazyflie is, at priority 1."""
        self.planner.tell_state(state)
        self.priority = PRIORITY_HIGHLEVEL

    def age_s(self, t_s: float) -> float:
        return t_s - self.setpoint.timestamp_s

    # CRTP
    def rpyt(self, data: bytes, t_s: float) -> None:
        if len(data) != 14:
            return
        roll, pitch, yaw, thrust = struct.unpack("<fffH", data)
        if self.priority == PRIORITY_DISABLE:
            self._thrust_locked = True
        if thrust == 0:
            self._thrust_locked = False
        sp = Setpoint()
        sp.thrust = 0.0 if self._thrust_locked or thrust < MIN_THRUST else float(min(thrust, MAX_THRUST))
        if self.flightmode("althold"):
            sp.thrust = 0.0
            sp.mode["z"] = VELOCITY
            sp.velocity[2] = (thrust - 32767.0) / 32767.0
        if self.flightmode("poshold"):
            sp.mode["x"] = sp.mode["y"] = VELOCITY
            sp.velocity[0], sp.velocity[1] = pitch / 30.0, roll / 30.0
        else:
            for axis, value, key in ((0, roll, "stabModeRoll"), (1, pitch, "stabModePitch")):
                name = ("roll", "pitch")[axis]
                if int(self.flightmode(key)) == 0:  # RATE
                    sp.mode[name] = VELOCITY
                    sp.attitude_rate[axis] = value
                else:  # ANGLE
                    sp.mode[name] = ABS
                    sp.attitude[axis] = value
        if int(self.flightmode("stabModeYaw")) == 0:
            sp.mode["yaw"] = VELOCITY
            sp.attitude_rate[2] = -yaw  # the legacy packet's yaw rate is inverted
        else:
            sp.mode["yaw"] = ABS
            sp.attitude[2] = yaw
        self.set(sp, PRIORITY_CRTP, t_s)

    def generic(self, channel: int, data: bytes, t_s: float, state) -> None:
        if not data:
            return
        if channel == GENERIC_META:
            if data[0] == META_NOTIFY_SETPOINT_STOP and len(data) == 5:
                self.relax(state)
            return
        if channel != GENERIC_SETPOINT:
            return
        sp = decode_generic(data[0], data[1:])
        if sp is not None:
            self.set(sp, PRIORITY_CRTP, t_s)


def decode_generic(kind: int, body: bytes) -> Setpoint | None:
    """One generic setpoint packet's setpoint (None for an unknown type or a wrong length)."""
    sp = Setpoint()
    m = sp.mode
    if kind == 0:  # stop: the null setpoint
        return sp
    if kind in (1, 8):  # velocity world (1: legacy, yaw rate inverted)
        if len(body) != 16:
            return None
        vx, vy, vz, yawrate = struct.unpack("<ffff", body)
        m["x"] = m["y"] = m["z"] = m["yaw"] = VELOCITY
        sp.velocity = [vx, vy, vz]
        sp.attitude_rate[2] = -yawrate if kind == 1 else yawrate
        return sp
    if kind in (2, 9):  # z distance
        if len(body) != 16:
            return None
        roll, pitch, yawrate, z = struct.unpack("<ffff", body)
        m["z"], m["yaw"], m["roll"], m["pitch"] = ABS, VELOCITY, ABS, ABS
        sp.position[2] = z
        sp.attitude_rate[2] = -yawrate if kind == 2 else yawrate
        sp.attitude[0], sp.attitude[1] = roll, pitch
        return sp
    if kind == 4:  # altitude hold
        if len(body) != 16:
            return None
        roll, pitch, yawrate, vz = struct.unpack("<ffff", body)
        m["z"], m["yaw"], m["roll"], m["pitch"] = VELOCITY, VELOCITY, ABS, ABS
        sp.velocity[2] = vz
        sp.attitude_rate[2] = yawrate
        sp.attitude[0], sp.attitude[1] = roll, pitch
        return sp
    if kind in (5, 10):  # hover: body-frame velocity at a height
        if len(body) != 16:
            return None
        vx, vy, yawrate, z = struct.unpack("<ffff", body)
        m["z"], m["yaw"], m["x"], m["y"] = ABS, VELOCITY, VELOCITY, VELOCITY
        sp.position[2] = z
        sp.attitude_rate[2] = -yawrate if kind == 5 else yawrate
        sp.velocity[0], sp.velocity[1] = vx, vy
        sp.velocity_body = True
        return sp
    if kind == 6:  # full state
        if len(body) != 28:
            return None
        v = struct.unpack("<hhhhhhhhhIhhh", body)
        for i, axis in enumerate("xyz"):
            m[axis] = ABS
            sp.position[i], sp.velocity[i], sp.acceleration[i] = v[i] / 1000, v[3 + i] / 1000, v[6 + i] / 1000
        sp.attitude_rate = [r * 180 / (math.pi * 1000) for r in v[10:13]]
        m["quat"] = ABS
        qx, qy, qz, qw = quat_decompress(v[9])
        sp.attitude[2] = math.degrees(math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
        return sp
    if kind == 7:  # position
        if len(body) != 16:
            return None
        x, y, z, yaw = struct.unpack("<ffff", body)
        m["x"] = m["y"] = m["z"] = m["yaw"] = ABS
        sp.position = [x, y, z]
        sp.attitude[2] = yaw
        return sp
    if kind == 11:  # manual
        if len(body) != 15:
            return None
        roll, pitch, yawrate, thrust, rate = struct.unpack("<fffHB", body)
        if rate:
            m["roll"] = m["pitch"] = VELOCITY
            sp.attitude_rate[0], sp.attitude_rate[1] = roll, pitch
        else:
            m["roll"] = m["pitch"] = ABS
            sp.attitude[0], sp.attitude[1] = roll, pitch
        m["yaw"] = VELOCITY
        sp.attitude_rate[2] = yawrate
        sp.thrust = float(thrust)
        return sp
    return None  # CPPM emulation (3) and unknown types: not simulated


def quat_decompress(comp: int) -> tuple[float, float, float, float]:
    """``quatdecompress``: the largest of x, y, z, w omitted, the others 9 bits and a sign."""
    mask = (1 << 9) - 1
    largest = comp >> 30
    q = [0.0] * 4
    total = 0.0
    for i in (3, 2, 1, 0):
        if i != largest:
            mag, neg = comp & mask, (comp >> 9) & 1
            comp >>= 10
            q[i] = math.sqrt(0.5) * mag / mask * (-1 if neg else 1)
            total += q[i] * q[i]
    q[largest] = math.sqrt(max(0.0, 1.0 - total))
    return q[0], q[1], q[2], q[3]
