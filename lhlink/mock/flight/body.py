"""A Crazyflie 2.1 (with the paper's three decks) as a rigid body with four motors and a floor.

World frame: the Lighthouse frame, z up. Body frame: x forward, y left, z up.
Motors in X: M1 front right, M2 back right, M3 back left, M4 front left, as
on the Crazyflie; each motor's thrust follows the Crazyflie 2.x static
thrust curve of its PWM command (Foerster 2015) through a first-order lag.
Everything is plain Python floats: one step is a few microseconds, so the
mock integrates at 1 kHz in real time. The IMU reads what this body does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ...estimate.constants import GRAVITY

MASS_KG = 0.028  # so that the PID controller's thrust base (36000) nearly hovers it, as tuned
ARM_M = 0.046 / math.sqrt(2)  # motor offset along x and y from the centre
INERTIA = (2.0e-5, 2.0e-5, 3.3e-5)  # kg m^2, about x, y, z
TORQUE_PER_THRUST_M = 0.006  # rotor drag torque over thrust
MOTOR_TIME_CONSTANT_S = 0.015
MOTOR_X = (1, -1, -1, 1)  # M1..M4 x sign
MOTOR_Y = (-1, -1, 1, 1)  # y sign
MOTOR_SPIN = (-1, 1, -1, 1)  # yaw reaction torque sign
LINEAR_DRAG = 0.01  # N per m/s
HARD_IMPACT_M_S = 1.5
"""Hitting the floor faster than this tips the Crazyflie over (the supervisor then sees it tumbled)."""


def thrust_n(pwm: float) -> float:
    """One motor's static thrust (N) for its PWM command 0..65535 (Crazyflie 2.x identification)."""
    return max(0.0, 2.130295e-11 * pwm * pwm + 1.032633e-6 * pwm + 5.484560e-4) if pwm > 0 else 0.0


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def rotation(q) -> tuple:
    """Body -> world rotation matrix (row-major 3x3 tuple) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def euler(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) as the firmware's estimator reads them from its quaternion."""
    w, x, y, z = q
    yaw = math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)
    pitch = math.asin(max(-1.0, min(1.0, -2 * (x * z - w * y))))
    roll = math.atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z)
    return roll, pitch, yaw


@dataclass
class BodyState:
    position: list
    velocity: list
    q: tuple  # attitude quaternion (w, x, y, z), body -> world
    omega: list  # body rates, rad/s
    acceleration: list  # world frame, m/s^2 (what the accelerometer integrates)

    @property
    def yaw_rad(self) -> float:
        return euler(self.q)[2]


class Body:
    def __init__(self, position, yaw_rad: float = 0.0, tilt_rad: tuple = (0.0, 0.0)):
        half = yaw_rad / 2
        q = (math.cos(half), 0.0, 0.0, math.sin(half))
        for axis, angle in enumerate(tilt_rad):  # a floor that is not quite level
            r = [0.0, 0.0, 0.0]
            r[axis] = math.sin(angle / 2)
            q = _quat_mul(q, (math.cos(angle / 2), *r))
        self.state = BodyState(list(position), [0.0] * 3, q, [0.0] * 3, [0.0] * 3)
        self.motor_thrust = [0.0] * 4
        self.on_floor = position[2] <= 0.0
        self.tipped_over = False

    def step(self, dt: float, pwm) -> None:
        s = self.state
        k = min(1.0, dt / MOTOR_TIME_CONSTANT_S)
        for i in range(4):
            self.motor_thrust[i] += (thrust_n(pwm[i]) - self.motor_thrust[i]) * k
        f = self.motor_thrust
        total = f[0] + f[1] + f[2] + f[3]
        tau = (ARM_M * sum(MOTOR_Y[i] * f[i] for i in range(4)),
               -ARM_M * sum(MOTOR_X[i] * f[i] for i in range(4)),
               TORQUE_PER_THRUST_M * sum(MOTOR_SPIN[i] * f[i] for i in range(4)))
        R = rotation(s.q)
        acc = [R[i][2] * total / MASS_KG - LINEAR_DRAG * s.velocity[i] / MASS_KG for i in range(3)]
        acc[2] -= GRAVITY
        if self.on_floor:
            if acc[2] <= 0.0 or self.tipped_over:  # resting: the floor carries the weight
                s.velocity = [0.0, 0.0, 0.0]
                s.omega = [0.0, 0.0, 0.0]
                s.acceleration = [0.0, 0.0, 0.0]
                return
            self.on_floor = False
        wx, wy, wz = s.omega
        ix, iy, iz = INERTIA
        dw = ((tau[0] - (iz - iy) * wy * wz) / ix, (tau[1] - (ix - iz) * wz * wx) / iy,
              (tau[2] - (iy - ix) * wx * wy) / iz)
        s.omega = [wx + dw[0] * dt, wy + dw[1] * dt, wz + dw[2] * dt]
        dq = _quat_mul(s.q, (0.0, s.omega[0] * dt / 2, s.omega[1] * dt / 2, s.omega[2] * dt / 2))
        q = tuple(a + b for a, b in zip(s.q, dq))
        norm = math.sqrt(sum(c * c for c in q))
        s.q = tuple(c / norm for c in q)
        s.velocity = [v + a * dt for v, a in zip(s.velocity, acc)]
        s.position = [p + v * dt for p, v in zip(s.position, s.velocity)]
        s.acceleration = acc
        if s.position[2] <= 0.0:
            self._touch_down()

    @property
    def at_rest(self) -> bool:
        """On the floor with the rotors stopped: a step would change nothing."""
        return self.on_floor and not any(self.motor_thrust)

    def idle(self, dt: float) -> None:
        """Time passes at rest: nothing moves."""

    def _touch_down(self) -> None:
        s = self.state
        impact = -s.velocity[2]
        s.position[2] = 0.0
        roll, pitch, yaw = euler(s.q)
        if impact > HARD_IMPACT_M_S:
            self.tipped_over = True  # it lands on its side
            half = math.pi / 4
            s.q = _quat_mul((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
                            (math.cos(half), math.sin(half), 0.0, 0.0))
        else:
            s.q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))  # it settles on its legs
        s.velocity = [0.0, 0.0, 0.0]
        s.omega = [0.0, 0.0, 0.0]
        s.acceleration = [0.0, 0.0, 0.0]
        self.on_floor = True

    def accelerometer_g(self) -> tuple[float, float, float]:
        """Specific force in the body frame, in g: 1 g up when resting level."""
        s = self.state
        R = rotation(s.q)
        f = [s.acceleration[0], s.acceleration[1], s.acceleration[2] + GRAVITY]
        return tuple(sum(R[j][i] * f[j] for j in range(3)) / GRAVITY for i in range(3))
