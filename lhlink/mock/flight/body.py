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
        # written out rather than in loops (a step runs a thousand times a simulated second);
        # each sum adds in the order, and from the 0.0, that sum() would
        s = self.state
        k = min(1.0, dt / MOTOR_TIME_CONSTANT_S)
        f = self.motor_thrust
        for i in range(4):
            f[i] += (thrust_n(pwm[i]) - f[i]) * k
        f0, f1, f2, f3 = f
        total = f0 + f1 + f2 + f3
        (y0, y1, y2, y3), (x0, x1, x2, x3), (z0, z1, z2, z3) = MOTOR_Y, MOTOR_X, MOTOR_SPIN
        tau = (ARM_M * (0.0 + y0 * f0 + y1 * f1 + y2 * f2 + y3 * f3),
               -ARM_M * (0.0 + x0 * f0 + x1 * f1 + x2 * f2 + x3 * f3),
               TORQUE_PER_THRUST_M * (0.0 + z0 * f0 + z1 * f1 + z2 * f2 + z3 * f3))
        R = rotation(s.q)
        v = s.velocity
        acc = [R[0][2] * total / MASS_KG - LINEAR_DRAG * v[0] / MASS_KG,
               R[1][2] * total / MASS_KG - LINEAR_DRAG * v[1] / MASS_KG,
               R[2][2] * total / MASS_KG - LINEAR_DRAG * v[2] / MASS_KG]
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
        q0, q1, q2, q3 = s.q
        q0, q1, q2, q3 = q0 + dq[0], q1 + dq[1], q2 + dq[2], q3 + dq[3]
        norm = math.sqrt(0.0 + q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        s.q = (q0 / norm, q1 / norm, q2 / norm, q3 / norm)
        v = [v[0] + acc[0] * dt, v[1] + acc[1] * dt, v[2] + acc[2] * dt]
        s.velocity = v
        p = s.position
        s.position = [p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt]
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
