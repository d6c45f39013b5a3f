"""The firmware's PID controller (``controller_pid.c`` and its position and attitude controllers).

Position at 100 Hz: position PID to a velocity, velocity PID to roll and
pitch (limited to 20 degrees) and thrust (base 36000 PWM plus 1000 per PID
unit). Attitude at 500 Hz: angle PID to rates, rate PID to int16 commands,
mixed into four motors as the firmware's legacy power distribution does.
Units and signs are the firmware's: degrees, the legacy inverted pitch,
PWM. Gains are read from the parameters (``pid_attitude.*``, ``pid_rate.*``,
``posCtlPid.*``, ``velCtlPid.*``) so that changing one changes the flight.
"""
from __future__ import annotations

import math

from .setpoint import ABS, DISABLE, VELOCITY, Setpoint

POSITION_RATE_HZ, ATTITUDE_RATE_HZ = 100, 500
THRUST_SCALE = 1000.0
UINT16_MAX = 65535
INT16_MAX = 32767
STOPPED = (0.0, 0.0, 0.0, 0.0)
RP_LIMIT_OVERHEAD, VEL_MAX_OVERHEAD = 1.10, 1.10
DEFAULT_INTEGRATION_LIMIT = 5000.0
INTEGRATION_LIMITS = {"roll_rate": 33.3, "pitch_rate": 33.3, "yaw_rate": 166.7,
                      "roll": 20.0, "pitch": 20.0, "yaw": 360.0}


class Pid:
    def __init__(self, dt: float, i_limit: float = DEFAULT_INTEGRATION_LIMIT, wrap: bool = False):
        self.dt, self.i_limit, self.wrap = dt, i_limit, wrap
        self.reset()

    def reset(self, measured: float = 0.0) -> None:
        """``pidReset``: the integral cleared, the derivative restarted from ``measured``."""
        self.integ, self.prev_measured = 0.0, measured

    def update(self, gains, desired: float, measured: float, output_limit: float = 0.0) -> float:
        """``pidUpdate``: the derivative is of the measurement (no kick on a setpoint step)."""
        kp, ki, kd, kff = gains
        error = desired - measured
        delta = self.prev_measured - measured
        if self.wrap:
            error = (error + 180.0) % 360.0 - 180.0
            delta = (delta + 180.0) % 360.0 - 180.0
        self.prev_measured = measured
        self.integ = max(-self.i_limit, min(self.i_limit, self.integ + error * self.dt))
        out = kp * error + ki * self.integ + kd * delta / self.dt + kff * desired
        return max(-output_limit, min(output_limit, out)) if output_limit > 0 else out


def _cap_angle(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class PidController:
    def __init__(self, param):
        """``param(name)`` reads a parameter's current value."""
        self.param = param
        dp, da = 1.0 / POSITION_RATE_HZ, 1.0 / ATTITUDE_RATE_HZ
        self.pos = {a: Pid(dp) for a in "xyz"}
        self.vel = {a: Pid(dp) for a in "xyz"}
        self.att = {a: Pid(da, INTEGRATION_LIMITS[a], wrap=a == "yaw") for a in ("roll", "pitch", "yaw")}
        self.rate = {a: Pid(da, INTEGRATION_LIMITS[a + "_rate"]) for a in ("roll", "pitch", "yaw")}
        self.attitude_desired = [0.0, 0.0, 0.0]  # roll, pitch (legacy sign), yaw, deg
        self.rate_desired = [0.0, 0.0, 0.0]
        self.thrust = 0.0
        self.command = (0.0, 0.0, 0.0)  # roll, pitch, yaw int16 outputs
        self._previous_mode = None
        self._idle_state = None  # the state the last idle step reset the loops to

    def _gains(self, group: str, prefix: str):
        names = _GAIN_NAMES.get((group, prefix))
        if names is None:
            names = _GAIN_NAMES[group, prefix] = tuple(f"{group}.{prefix}{g}"
                                                       for g in ("kp", "ki", "kd", "kff"))
        p = self.param
        return p(names[0]), p(names[1]), p(names[2]), p(names[3])

    def _reinitialize(self, state) -> None:
        for axis, actual in zip("xyz", state.position):  # as controller_pid.c resets them
            self.pos[axis].reset(actual)
            self.vel[axis].reset()
        for axis, actual in zip(("roll", "pitch", "yaw"), (state.roll_deg, state.pitch_deg, state.yaw_deg)):
            self.att[axis].reset(actual)
            self.rate[axis].reset()
        self.attitude_desired[0], self.attitude_desired[1] = state.roll_deg, state.pitch_deg

    def step(self, setpoint: Setpoint, state, step: int) -> tuple[float, float, float, float]:
        """One stabilizer step (500 Hz, ``step`` counts them); returns the four motor PWMs."""
        mode = tuple(setpoint.mode.values())
        if mode != self._previous_mode:
            self._reinitialize(state)
            self._previous_mode = mode
        if setpoint.mode["z"] == DISABLE and setpoint.thrust == 0:
            if state is self._idle_state:  # reset to this very state already: nothing changes
                return STOPPED
            return self._idle(state)  # what the loops below end in without thrust, uncomputed
        self._idle_state = None
        attitude_step = True
        if attitude_step:
            if setpoint.mode["yaw"] == VELOCITY:
                self.attitude_desired[2] = _cap_angle(self.attitude_desired[2]
                                                      + setpoint.attitude_rate[2] / ATTITUDE_RATE_HZ)
            elif setpoint.mode["yaw"] == ABS:
                self.attitude_desired[2] = setpoint.attitude[2]
            self.attitude_desired[2] = _cap_angle(self.attitude_desired[2])
        if step % (ATTITUDE_RATE_HZ // POSITION_RATE_HZ) == 0:
            self._position(setpoint, state)
        if setpoint.mode["z"] == DISABLE:
            self.thrust = setpoint.thrust
        if setpoint.mode["x"] == DISABLE or setpoint.mode["y"] == DISABLE:
            self.attitude_desired[0], self.attitude_desired[1] = setpoint.attitude[0], setpoint.attitude[1]
        measured = (state.roll_deg, state.pitch_deg, state.yaw_deg)
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            self.rate_desired[i] = self.att[axis].update(self._gains("pid_attitude", axis + "_"),
                                                         self.attitude_desired[i], measured[i])
        if setpoint.mode["roll"] == VELOCITY:
            self.rate_desired[0] = setpoint.attitude_rate[0]
        if setpoint.mode["pitch"] == VELOCITY:
            self.rate_desired[1] = setpoint.attitude_rate[1]
        gyro = (state.gyro_dps[0], -state.gyro_dps[1], state.gyro_dps[2])  # legacy pitch rate sign
        out = [max(-INT16_MAX, min(INT16_MAX, self.rate[axis].update(
            self._gains("pid_rate", axis + "_"), self.rate_desired[i], gyro[i])))
            for i, axis in enumerate(("roll", "pitch", "yaw"))]
        roll, pitch, yaw = out[0], out[1], -out[2]
        thrust = self.thrust
        if thrust == 0:
            return self._idle(state)
        self.command = (roll, pitch, yaw)
        r, p = roll / 2, pitch / 2
        motors = (thrust - r + p + yaw, thrust - r - p - yaw, thrust + r - p + yaw, thrust + r + p - yaw)
        return tuple(max(0.0, min(float(UINT16_MAX), m)) for m in motors)

    def _idle(self, state) -> tuple[float, float, float, float]:
        """No thrust: the loops reset and hold the current yaw, the motors stop."""
        self.thrust = 0.0
        self._reinitialize(state)
        self.attitude_desired[2] = state.yaw_deg
        self.command = (0.0, 0.0, 0.0)
        self._idle_state = state
        return STOPPED

    def _position(self, setpoint: Setpoint, state) -> None:
        p = self.param
        c, s = math.cos(math.radians(state.yaw_deg)), math.sin(math.radians(state.yaw_deg))

        def body(v):
            return v[0] * c + v[1] * s, -v[0] * s + v[1] * c

        sp_body, st_body = body(setpoint.position), body(state.position)
        vel_limit = (p("posCtlPid.xVelMax") * VEL_MAX_OVERHEAD, p("posCtlPid.yVelMax") * VEL_MAX_OVERHEAD,
                     max(p("posCtlPid.zVelMax"), 0.5) * VEL_MAX_OVERHEAD)
        v_sp = list(setpoint.velocity)
        if not setpoint.velocity_body:
            v_sp[0], v_sp[1] = body(setpoint.velocity)
        for i, axis in enumerate("xy"):
            if setpoint.mode[axis] == ABS:
                v_sp[i] = self.pos[axis].update(self._pos_gains(axis), sp_body[i], st_body[i],
                                                vel_limit[i])
        if setpoint.mode["z"] == ABS:
            v_sp[2] = self.pos["z"].update(self._pos_gains("z"), setpoint.position[2],
                                           state.position[2], vel_limit[2])
        sv = body(state.velocity)
        r_limit, p_limit = p("posCtlPid.rLimit"), p("posCtlPid.pLimit")
        pitch = -self.vel["x"].update(self._vel_gains("x"), v_sp[0], sv[0], p_limit * RP_LIMIT_OVERHEAD)
        roll = -self.vel["y"].update(self._vel_gains("y"), v_sp[1], sv[1], r_limit * RP_LIMIT_OVERHEAD)
        self.attitude_desired[0] = max(-r_limit, min(r_limit, roll))
        self.attitude_desired[1] = max(-p_limit, min(p_limit, pitch))
        raw = self.vel["z"].update(self._vel_gains("z"), v_sp[2], state.velocity[2],
                                   UINT16_MAX / 2 / THRUST_SCALE)
        thrust = raw * THRUST_SCALE + p("posCtlPid.thrustBase")
        self.thrust = max(0.0, min(float(UINT16_MAX), max(thrust, p("posCtlPid.thrustMin"))))

    def _pos_gains(self, axis: str):
        p = self.param
        return tuple(p(name) for name in _POS_GAINS[axis])

    def _vel_gains(self, axis: str):
        p = self.param
        return tuple(p(name) for name in _VEL_GAINS[axis])


_GAIN_NAMES: dict = {}  # (group, prefix) -> the four gains' parameter names, as first asked
_POS_GAINS = {a: tuple(f"posCtlPid.{a}{g}" for g in ("Kp", "Ki", "Kd", "Kff")) for a in "xyz"}
_VEL_GAINS = {a: tuple(f"velCtlPid.v{a}{g}" for g in ("Kp", "Ki", "Kd", "KFF")) for a in "xyz"}
