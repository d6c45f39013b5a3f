"""The high-level commander's planner: piecewise 7th-order polynomials, as ``planner.c``/``pptraj.c``.

Takeoff, land and go-to plan one piece from the current setpoint (position,
velocity, acceleration, yaw) to the goal with zero jerk at both ends;
uploaded trajectories (memory type 0x12) are lists of ``poly4d`` pieces
(8 coefficients for x, y, z and yaw, and a duration), flown with a time
scale, reversed, or shifted to start where the Crazyflie is. The planner
states are the firmware's: idle (motors off), flying, landing, disabled.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

IDLE, FLYING, LANDING, DISABLED = 0, 1, 2, 3
"""``enum trajectory_state``."""
PP_SIZE = 8
POLY4D_BYTES = 4 * PP_SIZE * 4 + 4
TRAJECTORY_MEMORY_BYTES = 4096  # trajectories_memory in crtp_commander_high_level.c
NUM_TRAJECTORY_DEFINITIONS = 10
ALL_GROUPS = 0


def normalize_radians(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def shortest_signed_angle(start: float, goal: float) -> float:
    diff = goal - start
    return math.atan2(math.sin(diff), math.cos(diff))


def poly7_nojerk(T, x0, dx0, ddx0, xf, dxf, ddxf) -> list[float]:
    if T <= 0:
        return [xf, dxf, ddxf / 2] + [0.0] * 5
    T2, T4, T5, T6, T7 = T ** 2, T ** 4, T ** 5, T ** 6, T ** 7
    return [x0, dx0, ddx0 / 2, 0.0,
            -(5 * (14 * x0 - 14 * xf + 8 * T * dx0 + 6 * T * dxf + 2 * T2 * ddx0 - T2 * ddxf)) / (2 * T4),
            (84 * x0 - 84 * xf + 45 * T * dx0 + 39 * T * dxf + 10 * T2 * ddx0 - 7 * T2 * ddxf) / T5,
            -(140 * x0 - 140 * xf + 72 * T * dx0 + 68 * T * dxf + 15 * T2 * ddx0 - 13 * T2 * ddxf) / (2 * T6),
            (2 * (10 * x0 - 10 * xf + 5 * T * dx0 + 5 * T * dxf + T2 * ddx0 - T2 * ddxf)) / T7]


def _polyval(p, t):
    x = 0.0
    for c in reversed(p):
        x = x * t + c
    return x


def _derivative(p):
    return [i * p[i] for i in range(1, len(p))] + [0.0]


@dataclass
class Piece:
    duration: float
    coeffs: list  # 4 lists of 8: x, y, z, yaw

    @classmethod
    def from_bytes(cls, data: bytes) -> "Piece":
        values = struct.unpack("<33f", data[:POLY4D_BYTES])
        return cls(values[32], [list(values[8 * k:8 * k + 8]) for k in range(4)])

    def stretched(self, s: float) -> "Piece":
        return Piece(self.duration * s, [[c / s ** i for i, c in enumerate(p)] for p in self.coeffs])

    def reflected(self) -> "Piece":
        return Piece(self.duration, [[-c if i % 2 else c for i, c in enumerate(p)] for p in self.coeffs])

    def shifted(self, dx, dy, dz) -> "Piece":
        coeffs = [list(p) for p in self.coeffs]
        for k, d in enumerate((dx, dy, dz)):
            coeffs[k][0] += d
        return Piece(self.duration, coeffs)

    def eval(self, t: float) -> "Eval":
        pos = [_polyval(p, t) for p in self.coeffs[:3]]
        d1 = [_derivative(p) for p in self.coeffs]
        d2 = [_derivative(p) for p in d1[:3]]
        return Eval(pos, [_polyval(p, t) for p in d1[:3]], [_polyval(p, t) for p in d2],
                    _polyval(self.coeffs[3], t), _polyval(d1[3], t))


@dataclass
class Eval:
    pos: list = field(default_factory=lambda: [0.0] * 3)
    vel: list = field(default_factory=lambda: [0.0] * 3)
    acc: list = field(default_factory=lambda: [0.0] * 3)
    yaw: float = 0.0  # rad
    yaw_rate: float = 0.0  # rad/s

    def at_rest(self) -> "Eval":
        return Eval(list(self.pos), [0.0] * 3, [0.0] * 3, self.yaw, 0.0)


@dataclass
class Trajectory:
    pieces: list
    t_begin: float = 0.0
    timescale: float = 1.0
    shift: tuple = (0.0, 0.0, 0.0)
    shift_yaw: float = 0.0

    def eval(self, t: float) -> Eval:
        t -= self.t_begin
        for piece in self.pieces:
            if t <= piece.duration * self.timescale:
                return self._transform(piece.stretched(self.timescale).eval(t))
            t -= piece.duration * self.timescale
        end = self.pieces[-1]
        return self._transform(end.eval(end.duration)).at_rest()

    def eval_reversed(self, t: float) -> Eval:
        t -= self.t_begin
        for piece in reversed(self.pieces):
            if t <= piece.duration * self.timescale:
                p = piece.shifted(*self.shift).stretched(self.timescale).reflected()
                return p.eval(t - piece.duration * self.timescale)
            t -= piece.duration * self.timescale
        ev = self.pieces[0].eval(0.0)
        ev.pos = [a + b for a, b in zip(ev.pos, self.shift)]
        return ev.at_rest()

    def finished(self, t: float) -> bool:
        return t - self.t_begin >= sum(p.duration for p in self.pieces) * self.timescale

    def _transform(self, ev: Eval) -> Eval:
        r = normalize_radians(self.shift_yaw)
        c, s = math.cos(r), math.sin(r)

        def rot(v):
            return [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
        pos = [a + b for a, b in zip(rot(ev.pos), self.shift)]
        return Eval(pos, rot(ev.vel), rot(ev.acc), ev.yaw + r, ev.yaw_rate)


class Planner:
    """The planner and the high-level commander around it (group mask, trajectory memory)."""

    def __init__(self):
        self.state = IDLE
        self.trajectory: Trajectory | None = None
        self.reversed = False
        self.group_mask = 0  # hlCommander.groupmask: the groups this Crazyflie belongs to
        self.memory = bytearray(TRAJECTORY_MEMORY_BYTES)
        self.definitions: dict[int, tuple[int, int, int]] = {}  # id -> (type, offset, pieces)
        # the last setpoint (or, while idle, the state), where plans start from
        self.pos, self.vel, self.yaw = [0.0] * 3, [0.0] * 3, 0.0

    def in_group(self, mask: int) -> bool:
        return mask == ALL_GROUPS or (mask & self.group_mask) != 0

    def tell_state(self, state) -> None:
        self.pos, self.vel, self.yaw = list(state.position), list(state.velocity), state.yaw_rad

    def stop(self) -> None:
        self.state = IDLE

    def disable(self) -> None:
        self.state = DISABLED

    @property
    def stopped(self) -> bool:
        return self.state == IDLE

    def current_goal(self, t: float) -> Eval | None:
        if self.state == LANDING and self.finished(t):
            self.state = IDLE
            return self._eval(t)
        if self.state in (FLYING, LANDING):
            return self._eval(t)
        return None

    def finished(self, t: float) -> bool:
        return self.trajectory is None or self.trajectory.finished(t)

    def _eval(self, t: float) -> Eval:
        return self.trajectory.eval_reversed(t) if self.reversed else self.trajectory.eval(t)

    def _plan_piece(self, t, duration, p0, y0, v0, dy0, a0, p1, y1, v1, dy1, a1, state) -> None:
        coeffs = [poly7_nojerk(duration, p0[k], v0[k], a0[k], p1[k], v1[k], a1[k]) for k in range(3)]
        coeffs.append(poly7_nojerk(duration, y0, dy0, 0.0, y1, dy1, 0.0))
        self.trajectory = Trajectory([Piece(duration, coeffs)], t)
        self.reversed = False
        self.state = state

    def _takeoff_or_land(self, t, height, hover_yaw, duration, state) -> None:
        hover = [self.pos[0], self.pos[1], height]
        curr = normalize_radians(self.yaw)
        goal = curr + shortest_signed_angle(curr, normalize_radians(hover_yaw))
        zero = [0.0] * 3
        self._plan_piece(t, duration, list(self.pos), curr, zero, 0.0, zero, hover, goal, zero, 0.0,
                         zero, state)

    def takeoff(self, t, height, yaw, use_current_yaw, duration) -> int:
        if self.state != IDLE:
            return 1
        self._takeoff_or_land(t, height, self.yaw if use_current_yaw else yaw, duration, FLYING)
        return 0

    def land(self, t, height, yaw, use_current_yaw, duration) -> int:
        if self.state == LANDING:
            return 1
        self._takeoff_or_land(t, height, self.yaw if use_current_yaw else yaw, duration, LANDING)
        return 0

    def go_to(self, t, relative, linear, target, yaw, duration) -> int:
        if self.state in (IDLE, DISABLED):
            ev = Eval(list(self.pos), list(self.vel), [0.0] * 3, self.yaw, 0.0)
        else:
            ev = self._eval(t)
        if relative:
            target = [a + b for a, b in zip(target, ev.pos)]
            yaw += ev.yaw
        curr = normalize_radians(ev.yaw)
        delta = shortest_signed_angle(curr, normalize_radians(yaw))
        zero = [0.0] * 3
        if linear:
            vel = [(b - a) / duration for a, b in zip(ev.pos, target)]
            omz = delta / duration
            self._plan_piece(t, duration, ev.pos, curr, vel, omz, zero, target, curr + delta, vel,
                             omz, zero, FLYING)
        else:
            self._plan_piece(t, duration, ev.pos, curr, ev.vel, ev.yaw_rate, ev.acc, target,
                             curr + delta, zero, 0.0, zero, FLYING)
        return 0

    def write_memory(self, address: int, data: bytes) -> bool:
        if address + len(data) > len(self.memory):
            return False
        self.memory[address:address + len(data)] = data
        return True

    def define(self, trajectory_id: int, kind: int, offset: int, n_pieces: int) -> int:
        if trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
            return 8  # ENOEXEC
        self.definitions[trajectory_id] = (kind, offset, n_pieces)
        return 0

    def start(self, t, trajectory_id, timescale, relative_position, relative_yaw, reversed_) -> int:
        kind, offset, n = self.definitions.get(trajectory_id, (None, 0, 0))
        if kind != 0 or n == 0:  # only uncompressed poly4d trajectories are simulated
            return 0
        end = offset + n * POLY4D_BYTES
        if end > len(self.memory):
            return 0
        pieces = [Piece.from_bytes(bytes(self.memory[offset + k * POLY4D_BYTES:end]))
                  for k in range(n)]
        traj = Trajectory(pieces, t, timescale)
        self.trajectory, self.reversed, self.state = traj, reversed_, FLYING
        if relative_position:
            init = traj.eval_reversed(t) if reversed_ else traj.eval(t)
            traj.shift = tuple(a - b for a, b in zip(self.pos, init.pos))
            if relative_yaw:
                traj.shift_yaw = shortest_signed_angle(normalize_radians(init.yaw),
                                                       normalize_radians(self.yaw))
        return 0
