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
    """A Crazyflie standing still, turned ``yaw_deg`` about the vertical (which of the deck's
    hits fall close together, and so what its FPGA loses, depends on it), level unless tilted
    ``roll_deg`` and ``pitch_deg`` (about its x and y axes: Z-Y-X Euler angles, as a hand holds
    it)."""

    still = True  # its pose never changes: the deck need not ask it per hit

    def __init__(self, position, yaw_deg: float = 0.0, roll_deg: float = 0.0,
                 pitch_deg: float = 0.0):
        self.p = np.asarray(position, float)
        self.quaternion = quaternion_of(yaw_deg, roll_deg, pitch_deg)
        self.attitude_matrix = np.array(rotation(self.quaternion))

    def position(self, t: float) -> np.ndarray:
        return self.p.copy()

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(3)


class Carried:
    """Carried by hand from ``start`` through ``path`` at ``speed`` m/s, straight from point to
    point, beginning at simulated time ``t0`` and keeping the attitude ``quaternion``; still at
    the last point once there."""

    still = False

    def __init__(self, start, path, speed: float, t0: float, quaternion=(1.0, 0.0, 0.0, 0.0)):
        self.points = np.vstack([np.asarray(start, float)[None], np.asarray(path, float)])
        lengths = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.times = t0 + np.concatenate([[0.0], np.cumsum(lengths)]) / speed
        self.speed = speed
        self.quaternion = tuple(float(c) for c in quaternion)
        self.attitude_matrix = np.array(rotation(self.quaternion))

    @property
    def end_s(self) -> float:
        return float(self.times[-1])

    def _segment(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))

    def position(self, t: float) -> np.ndarray:
        if t >= self.times[-1]:
            return self.points[-1].copy()
        if t <= self.times[0]:
            return self.points[0].copy()
        k = self._segment(t)
        span = self.times[k + 1] - self.times[k]
        w = (t - self.times[k]) / span if span > 0 else 1.0
        return self.points[k] + w * (self.points[k + 1] - self.points[k])

    def velocity(self, t: float) -> np.ndarray:
        if not self.times[0] <= t < self.times[-1]:
            return np.zeros(3)
        k = self._segment(t)
        step = self.points[k + 1] - self.points[k]
        length = np.linalg.norm(step)
        return step / length * self.speed if length > 0 else np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(3)  # a steady hand between the points


def quaternion_of(yaw_deg: float, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> tuple:
    """The body -> world quaternion (w, x, y, z) of Z-Y-X Euler angles in degrees."""
    cy, sy = math.cos(math.radians(yaw_deg) / 2), math.sin(math.radians(yaw_deg) / 2)
    cp, sp = math.cos(math.radians(pitch_deg) / 2), math.sin(math.radians(pitch_deg) / 2)
    cr, sr = math.cos(math.radians(roll_deg) / 2), math.sin(math.radians(roll_deg) / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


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
        return getattr(self.motion, "still", False)

    def hold(self, motion) -> None:
        """A hand takes it: from now on it moves as ``motion`` (:mod:`..hand`)."""
        self.motion = motion
        self.state = self._state(self.t)

    def put_down(self, position, yaw_rad: float) -> None:
        """Set down level at ``position`` (on the floor) and left there."""
        self.hold(Stationary(position, math.degrees(yaw_rad)))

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
        self.held = None  # a hand's motion (Stationary, Carried) while it holds the body
        self._history: deque = deque()
        self._remember()

    def step(self, dt: float, pwm) -> None:
        if self.held is not None:  # the hand moves it, whatever the motors do
            self.idle(dt)
            return
        super().step(dt, pwm)
        self.t += dt
        self._remember()

    def idle(self, dt: float) -> None:
        self.t += dt
        if self.held is not None:
            self._follow()
        self._remember()

    def hold(self, motion) -> None:
        """A hand takes it: it moves as ``motion`` until put down (:mod:`..hand`)."""
        self.held = motion
        self.on_floor = self.tipped_over = False
        self._follow()
        self._history.clear()  # moved at once: no pose in between to look back on
        self._remember()

    def put_down(self, position, yaw_rad: float) -> None:
        """Set down level at ``position`` on the floor and let go: physics has it again."""
        self.held = None
        s = self.state
        s.position = [float(v) for v in position]
        s.q = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
        s.velocity, s.omega, s.acceleration = [0.0] * 3, [0.0] * 3, [0.0] * 3
        self.on_floor, self.tipped_over = True, False
        self._history.clear()
        self._remember()

    def _follow(self) -> None:
        m, s = self.held, self.state
        s.position = [float(v) for v in m.position(self.t)]
        s.velocity = [float(v) for v in m.velocity(self.t)]
        s.acceleration = [float(v) for v in m.acceleration(self.t)]
        s.q, s.omega = m.quaternion, [0.0, 0.0, 0.0]

    @property
    def at_rest(self) -> bool:
        if self.held is not None:
            return self.held.still  # held still: nothing moves, as on the floor
        return super().at_rest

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
        """Whether its pose does not change now: down, the rotors stopped (or held still)."""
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
