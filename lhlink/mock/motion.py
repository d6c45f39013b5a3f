"""How the simulated Crazyflie moves: scripted (on a stand, hand-held) or flown by its own motors.

A scripted motion gives position and acceleration analytically at any time
and keeps the deck level: the Crazyflie on a stand, or swept by hand with the
calibration wand. A flown one is the quadrotor body of :mod:`.flight.body`,
driven by the stabilizer; it keeps its recent history so the motion capture,
which sees the truth a latency late, can look back. Both answer the same
questions, so the Lighthouse deck, the IMU and the motion capture all see
one consistent truth.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..estimate.constants import GRAVITY
from .flight.body import Body, BodyState, rotation

IDENTITY = np.eye(3)


class Stationary:
    """A Crazyflie standing still, level, turned ``yaw_deg`` about the vertical (which of the
    deck's hits fall close together, and so what its FPGA loses, depends on it)."""

    def __init__(self, position, yaw_deg: float = 0.0):
        self.p = np.asarray(position, float)
        half = np.radians(yaw_deg) / 2
        self.quaternion = (float(np.cos(half)), 0.0, 0.0, float(np.sin(half)))
        c, s = np.cos(2 * half), np.sin(2 * half)
        self.attitude_matrix = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def position(self, t: float) -> np.ndarray:
        return self.p.copy()

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(3)


class Sweep:
    """A hand-held sweep, as with the calibration wand: a Lissajous figure in a box."""

    def __init__(self, center, amplitude, period_s=(6.0, 8.5, 4.0), start_s: float = 2.0):
        self.c = np.asarray(center, float)
        self.a = np.asarray(amplitude, float)
        self.w = 2 * np.pi / np.asarray(period_s, float)
        self.start = start_s

    def position(self, t: float) -> np.ndarray:
        tt = max(t - self.start, 0.0)
        return self.c + self.a * np.sin(self.w * tt)

    def velocity(self, t: float) -> np.ndarray:
        if t < self.start:
            return np.zeros(3)
        return self.a * self.w * np.cos(self.w * (t - self.start))

    def acceleration(self, t: float) -> np.ndarray:
        if t < self.start:
            return np.zeros(3)
        return -self.a * self.w ** 2 * np.sin(self.w * (t - self.start))


class ScriptedBody:
    """A scripted motion seen as a body the stabilizer steps (its motors move nothing)."""

    dynamic = False

    def __init__(self, motion):
        self.motion = motion
        self.t = 0.0
        self.state = self._state(0.0)

    def _state(self, t: float) -> BodyState:
        return BodyState(list(self.motion.position(t)), list(self.motion.velocity(t)),
                         getattr(self.motion, "quaternion", (1.0, 0.0, 0.0, 0.0)), [0.0, 0.0, 0.0],
                         list(self.motion.acceleration(t)))

    at_rest = False  # its motion runs on whatever the motors do

    @property
    def still(self) -> bool:
        """Whether its pose never changes (a standing Crazyflie): the deck need not ask it per hit."""
        return isinstance(self.motion, Stationary)

    def step(self, dt: float, pwm) -> None:
        self.t += dt
        self.state = self._state(self.t)

    def position(self, t: float) -> np.ndarray:
        return np.asarray(self.motion.position(t), float)

    def attitude(self, t: float) -> np.ndarray:
        return getattr(self.motion, "attitude_matrix", IDENTITY)

    def accelerometer_g(self) -> tuple[float, float, float]:
        a = self.state.acceleration
        return a[0] / GRAVITY, a[1] / GRAVITY, 1.0 + a[2] / GRAVITY

    @property
    def flying(self) -> bool:
        return False


class FlownBody(Body):
    """The quadrotor body, with the last second of its states for looking back."""

    dynamic = True
    HISTORY_S = 1.0

    def __init__(self, position, yaw_rad: float = 0.0, tilt_rad: tuple = (0.0, 0.0)):
        super().__init__(position, yaw_rad, tilt_rad)
        self.t = 0.0
        self._history: deque = deque()
        self._remember()

    def step(self, dt: float, pwm) -> None:
        super().step(dt, pwm)
        self.t += dt
        self._remember()

    def idle(self, dt: float) -> None:
        self.t += dt
        self._remember()

    def _remember(self) -> None:
        """Append the current pose; a pose held still keeps two entries, its first and last time."""
        s = self.state
        entry, h = (self.t, tuple(s.position), s.q), self._history
        if len(h) >= 2 and h[-1][1:] == entry[1:] == h[-2][1:]:
            h[-1] = entry
        else:
            h.append(entry)
        while len(h) > 1 and h[1][0] < self.t - self.HISTORY_S:  # keep one pose older than the window
            h.popleft()

    def _at(self, t: float):
        h = self._history
        if t >= h[-1][0] or len(h) == 1:
            return h[-1][1], h[-1][2]
        if t <= h[0][0]:
            return h[0][1], h[0][2]
        k = int((t - h[0][0]) / max(h[1][0] - h[0][0], 1e-9))  # uniform steps: start near
        k = max(0, min(len(h) - 2, k))
        while k > 0 and h[k][0] > t:
            k -= 1
        while k < len(h) - 2 and h[k + 1][0] < t:
            k += 1
        (t0, p0, q0), (t1, p1, _) = h[k], h[k + 1]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        return tuple(a + w * (b - a) for a, b in zip(p0, p1)), q0

    def position(self, t: float) -> np.ndarray:
        """Where the body was at ``t``; a moment ahead (a sweep due before the next step), where
        its velocity takes it."""
        ahead = t - self._history[-1][0]
        if ahead > 0:
            return np.asarray(self.state.position, float) + np.asarray(self.state.velocity) * ahead
        return np.asarray(self._at(t)[0], float)

    def attitude(self, t: float) -> np.ndarray:
        return np.asarray(rotation(self._at(t)[1]), float)

    @property
    def still(self) -> bool:
        """Whether its pose does not change now: down, the rotors stopped."""
        return self.at_rest

    @property
    def flying(self) -> bool:
        return not self.on_floor


def accelerometer_g(acceleration: np.ndarray) -> np.ndarray:
    """What a level accelerometer reads (g) for a world-frame acceleration (m/s^2)."""
    return (np.asarray(acceleration, float) + [0.0, 0.0, GRAVITY]) / GRAVITY


def yaw_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)
