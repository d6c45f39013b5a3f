"""The stabilizer loop, as ``stabilizer.c`` orders it, at 500 Hz.

Each step: the high-level commander publishes its setpoint (100 Hz), the
commander hands out the setpoint of the highest priority, the supervisor
updates its state (25 Hz) and overrides the setpoint where it must, the
controller turns it into motor commands, and the body moves. The controller
flies on the true state: the simulation models the onboard Lighthouse
estimators to measure them, not to close the loop through them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .body import Body, euler
from .commander import PRIORITY_HIGHLEVEL, Commander
from .controller import PidController
from .planner import DISABLED, IDLE, Planner
from .setpoint import ABS, DISABLE, Setpoint
from .supervisor import Supervisor

RATE_HZ = 500
BODY_SUBSTEPS = 2
HL_EVERY, SUPERVISOR_EVERY = 5, 20  # 100 Hz and 25 Hz
STOPPED = (0.0, 0.0, 0.0, 0.0)


@dataclass
class StateView:
    """The state as the firmware's modules read it (degrees, legacy inverted pitch)."""

    position: list
    velocity: list
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    gyro_dps: tuple
    acc_g: tuple

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


class Stabilizer:
    def __init__(self, body: Body, param, console):
        self.body = body
        self.param = param
        self.planner = Planner()
        self.commander = Commander(self.planner, lambda name: param(f"flightmode.{name}"))
        self.supervisor = Supervisor(console)
        self.controller = PidController(param)
        self.motors = (0.0, 0.0, 0.0, 0.0)
        self.steps = 0
        self._state_key, self._state = None, None

    def state(self) -> StateView:
        """The state the modules read; the same view (not to be changed) while the body's state
        holds the same values, as it does at rest: a Crazyflie on the floor costs its
        conversions once, not 500 times a second."""
        s = self.body.state
        key = (*s.position, *s.velocity, *s.q, *s.omega, *s.acceleration)
        if key != self._state_key:
            roll, pitch, yaw = euler(s.q)
            self._state = StateView(list(s.position), list(s.velocity), math.degrees(roll),
                                    -math.degrees(pitch), math.degrees(yaw),
                                    tuple(math.degrees(w) for w in s.omega),
                                    self.body.accelerometer_g())
            self._state_key = key
        return self._state

    def step(self, t: float) -> None:
        state = self.state()
        if self.steps % HL_EVERY == 0:
            setpoint = self._high_level(t, state)
            if setpoint is not None:
                self.commander.set(setpoint, PRIORITY_HIGHLEVEL, t)
        if self.steps % SUPERVISOR_EVERY == 0:
            self.supervisor.update(t, state.acc_g, any(m > 0 for m in self.motors),
                                   self.commander.age_s(t), self.planner.state,
                                   self.planner.finished(t))
        setpoint = self.supervisor.override(self.commander.setpoint)
        if self.supervisor.motors_allowed:
            motors = self.controller.step(setpoint, state, self.steps)
        else:  # the motors are stopped whatever the controller says: spare computing it
            motors = STOPPED
        if self.param("motorPowerSet.enable"):
            motors = tuple(float(self.param(f"motorPowerSet.m{i}")) for i in range(1, 5))
        self.motors = motors
        if motors == STOPPED and self.body.at_rest:
            self.body.idle(1.0 / RATE_HZ)
        else:
            dt = 1.0 / (RATE_HZ * BODY_SUBSTEPS)
            for _ in range(BODY_SUBSTEPS):
                self.body.step(dt, motors)
        self.steps += 1

    def _high_level(self, t: float, state: StateView) -> Setpoint | None:
        planner = self.planner
        goal = planner.current_goal(t)
        if planner.state in (IDLE, DISABLED):
            planner.tell_state(state)
            return Setpoint() if planner.state == IDLE else None  # stopped: motors off
        if goal is None:
            planner.disable()
            return None
        sp = Setpoint()
        sp.position, sp.velocity, sp.acceleration = list(goal.pos), list(goal.vel), list(goal.acc)
        sp.attitude[2] = math.degrees(goal.yaw)
        sp.attitude_rate[2] = math.degrees(goal.yaw_rate)
        sp.mode.update(x=ABS, y=ABS, z=ABS, roll=DISABLE, pitch=DISABLE, yaw=ABS, quat=DISABLE)
        planner.pos, planner.vel, planner.yaw = list(goal.pos), list(goal.vel), goal.yaw
        return sp
