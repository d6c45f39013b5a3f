"""How the simulated Crazyflie moves: fixed points, hand-held sweeps, or flight on command.

Every motion gives position and acceleration analytically at any time, so
the Lighthouse sweeps, the IMU and the motion capture all see one consistent
truth.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..estimate.constants import GRAVITY


class Stationary:
    def __init__(self, position):
        self.p = np.asarray(position, float)

    def position(self, t: float) -> np.ndarray:
        return self.p.copy()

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

    def acceleration(self, t: float) -> np.ndarray:
        if t < self.start:
            return np.zeros(3)
        return -self.a * self.w ** 2 * np.sin(self.w * (t - self.start))


@dataclass
class _Segment:
    t0: float
    t1: float
    coeffs: np.ndarray  # (6, 3) quintic in tau = t - t0


def _quintic(p0, v0, a0, p1, duration):
    """Coefficients of the quintic from (p0, v0, a0) to (p1, 0, 0) in ``duration`` seconds."""
    T = max(duration, 1e-3)
    c0, c1, c2 = p0, v0, a0 / 2
    m = np.array([[T ** 3, T ** 4, T ** 5], [3 * T ** 2, 4 * T ** 3, 5 * T ** 4],
                  [6 * T, 12 * T ** 2, 20 * T ** 3]])
    rhs = np.stack([p1 - (c0 + c1 * T + c2 * T ** 2), -(c1 + 2 * c2 * T), -(2 * c2) * np.ones(3)])
    c3, c4, c5 = np.linalg.solve(m, rhs)
    return np.stack([c0, c1, c2, c3, c4, c5])


@dataclass
class Flight:
    """Flight under the high-level commander: smooth quintic moves between set points.

    The planner is the commander's: each command starts a new segment from the
    current position, velocity and acceleration, ending at rest on the target.
    """

    start: np.ndarray
    segments: list[_Segment] = field(default_factory=list)
    flying: bool = False

    def __post_init__(self):
        self.start = np.asarray(self.start, float)

    def _state(self, t: float, derivative: int = 0) -> np.ndarray:
        seg = next((s for s in reversed(self.segments) if s.t0 <= t), None)
        if seg is None:
            return self.start.copy() if derivative == 0 else np.zeros(3)
        tau = min(t, seg.t1) - seg.t0
        powers = np.arange(6)
        if derivative == 0:
            basis = tau ** powers
        elif derivative == 1:
            basis = np.where(powers >= 1, powers * tau ** np.maximum(powers - 1, 0), 0.0)
        else:
            basis = np.where(powers >= 2, powers * (powers - 1) * tau ** np.maximum(powers - 2, 0), 0.0)
        value = basis @ seg.coeffs
        return value if t <= seg.t1 or derivative == 0 else np.zeros(3)

    def position(self, t: float) -> np.ndarray:
        return self._state(t, 0)

    def acceleration(self, t: float) -> np.ndarray:
        return self._state(t, 2)

    def go_to(self, t: float, target, duration_s: float) -> None:
        p0, v0, a0 = self._state(t, 0), self._state(t, 1), self._state(t, 2)
        self.segments = [s for s in self.segments if s.t0 < t]
        self.segments.append(_Segment(t, t + duration_s, _quintic(p0, v0, a0, np.asarray(target, float),
                                                                  duration_s)))

    def takeoff(self, t: float, height_m: float, duration_s: float) -> None:
        p = self.position(t)
        self.flying = True
        self.go_to(t, [p[0], p[1], height_m], duration_s)

    def land(self, t: float, height_m: float, duration_s: float) -> None:
        p = self.position(t)
        self.go_to(t, [p[0], p[1], height_m], duration_s)
        self.flying = False

    def stop(self, t: float) -> None:
        """Motors off: the Crazyflie drops to the floor."""
        p = self.position(t)
        self.go_to(t, [p[0], p[1], 0.0], 0.4)
        self.flying = False


def accelerometer_g(acceleration: np.ndarray) -> np.ndarray:
    """What a level accelerometer reads (g) for a world-frame acceleration (m/s^2)."""
    return (acceleration + [0.0, 0.0, GRAVITY]) / GRAVITY
