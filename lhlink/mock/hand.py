"""A hand that moves the mock's body while a client holds the link: place, carry, tilt, put down.

What a person does during cfclient's geometry wizard (the Crazyflie at the
origin, on the x axis, in the floor's plane, then carried through the
room), or with a hand-held recording: the body follows the hand, whatever
its motors do, until it is put down on the floor, where the scene's physics
has it again. Every sensor (Lighthouse deck, IMU, motion capture) sees the
moved body, on the simulated clock.

:class:`Hand` does it on a :class:`~.crazyflie.SimCrazyflie`; :class:`ControlChannel`
serves it to other processes over loopback TCP, in the line protocol of
:mod:`lhlink.protocol.hand` (``lhlink mock --control``). ``MockServer.place`` and
its siblings are the same in Python.
"""
from __future__ import annotations

import math
import selectors
import socket
import threading
import time

import numpy as np

from lhlink.protocol import hand as protocol
from lhlink.protocol.hand import Command, HandCommandError, Where

from ..errors import LhlinkError
from .flight.body import euler
from .motion import Carried, Stationary

MAX_CLIENTS = 8
WAIT_WALL_LIMIT_S = 60.0
"""A ``wait`` not over within this many wall seconds is answered with an error (a mock at
--speed 0 never gets there)."""
FLOOR_M = 0.0


class HandError(LhlinkError, ValueError):
    """What the hand was asked is not something a hand can do (a value out of range)."""


class Hand:
    """Moves ``cf``'s body at its simulated time (the caller holds the simulation's lock)."""

    def __init__(self, cf):
        self.cf = cf
        self.state = "free"  # protocol.STATES
        self._arrives_s = -math.inf  # a carry's end

    @property
    def body(self):
        return self.cf.body

    def place(self, position, yaw_deg: float = 0.0, roll_deg: float = 0.0,
              pitch_deg: float = 0.0) -> None:
        """Hold the body still at ``position`` (m), turned ``yaw_deg`` and tilted ``roll_deg``,
        ``pitch_deg`` (Z-Y-X Euler angles, degrees)."""
        position = _position(position, "place")
        angles = [_finite(a, "place") for a in (yaw_deg, roll_deg, pitch_deg)]
        self.body.hold(Stationary(position, *angles))
        self.state = "held"

    def carry(self, path, speed_m_s: float = 0.5) -> float:
        """Carry the body from where it is through ``path`` (points in m) at ``speed_m_s``,
        keeping its attitude; the simulated seconds it takes."""
        points = np.asarray(path, float)
        if points.ndim == 1 and points.size == 3:
            points = points[None]
        if points.ndim != 2 or points.shape[1] != 3 or not 1 <= len(points) <= protocol.MAX_WAYPOINTS:
            raise HandError(f"carry: a path is 1 to {protocol.MAX_WAYPOINTS} points of x, y, z")
        for point in points:
            _position(point, "carry")
        speed = _finite(speed_m_s, "carry")
        if not 0 < speed <= protocol.MAX_SPEED_M_S:
            raise HandError(f"carry: speed {speed:g} m/s: above 0, at most {protocol.MAX_SPEED_M_S:g}")
        t = self.cf.t
        motion = Carried(self.body.position(t), points, speed, t, tuple(self.body.state.q))
        self.body.hold(motion)
        self.state, self._arrives_s = "carried", motion.end_s
        return motion.end_s - t

    def tilt(self, roll_deg: float, pitch_deg: float) -> None:
        """Hold the body where it is, tilted so, its yaw kept."""
        where = self.where()
        self.place(where.position, where.yaw_deg, roll_deg, pitch_deg)

    def put_down(self) -> None:
        """Set it down on the floor below where it is, level, its yaw kept, and let go."""
        where = self.where()
        x, y, _ = where.position
        self.body.put_down((x, y, FLOOR_M), math.radians(where.yaw_deg))
        self.state = "down"

    def where(self) -> Where:
        t = self.cf.t
        roll, pitch, yaw = (math.degrees(a) for a in euler(self.body.state.q))
        if self.state == "carried" and t >= self._arrives_s:
            self.state = "held"  # arrived: held still at the last point
        return Where(t, tuple(float(v) for v in self.body.position(t)), yaw, roll, pitch,
                     self.state)


def _finite(value, verb: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise HandError(f"{verb}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise HandError(f"{verb}: {value!r} is not a finite number")
    return number


def _position(values, verb: str) -> tuple:
    values = list(np.ravel(np.asarray(values, dtype=object)))
    if len(values) != 3:
        raise HandError(f"{verb}: a position is three numbers x, y, z")
    point = tuple(_finite(v, verb) for v in values)
    if any(abs(v) > protocol.PLACE_LIMIT_M for v in point):
        raise HandError(f"{verb}: {point}: within {protocol.PLACE_LIMIT_M:g} m of the origin")
    return point


class ControlChannel:
    """The hand over loopback TCP, one thread: each line a command (:mod:`lhlink.protocol.hand`)
    answered in one line; a bad line is refused in one line and the connection stays open; a
    client sending more than a line's worth without a newline is refused and disconnected; at
    most :data:`MAX_CLIENTS` at once. ``server`` is the :class:`~.server.MockServer` whose
    Crazyflie it moves (under its lock)."""

    def __init__(self, server, port: int = 0, host: str = "127.0.0.1"):
        self.server = server
        self._sock = socket.create_server((host, port))
        self._sock.setblocking(False)
        self.host, self.port = host, self._sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._buffers: dict[socket.socket, bytearray] = {}
        self._waits: list = []  # (connection, simulated time to answer at, wall deadline)

    def start(self) -> "ControlChannel":
        self._thread = threading.Thread(target=self._serve, name=f"lhlink-hand-{self.port}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=5)
        for conn in list(self._buffers):
            conn.close()
        self._buffers.clear()
        self._sock.close()

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._sock, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                try:
                    for key, _ in sel.select(0.01):
                        if key.fileobj is self._sock:
                            self._accept(sel)
                        else:
                            self._readable(sel, key.fileobj)
                    self._answer_waits()
                except Exception as e:  # noqa: BLE001 - the channel outlives any failure
                    self.server.health.failed("mock's hand channel", e, self.server.cf.t)
                    self._stop.wait(0.01)
        finally:
            sel.close()

    def _accept(self, sel) -> None:
        try:
            conn, _ = self._sock.accept()
        except OSError:
            return
        if len(self._buffers) >= MAX_CLIENTS:
            _send(conn, f"error: {MAX_CLIENTS} clients already hold the hand")
            conn.close()
            return
        conn.setblocking(False)
        self._buffers[conn] = bytearray()
        sel.register(conn, selectors.EVENT_READ)
        _send(conn, protocol.GREETING)

    def _drop(self, sel, conn) -> None:
        sel.unregister(conn)
        self._buffers.pop(conn, None)
        self._waits = [w for w in self._waits if w[0] is not conn]
        conn.close()

    def _readable(self, sel, conn) -> None:
        try:
            data = conn.recv(protocol.MAX_LINE)
        except OSError:
            data = b""
        if not data:
            self._drop(sel, conn)
            return
        buffer = self._buffers[conn]
        buffer += data
        while b"\n" in buffer:
            line, _, rest = bytes(buffer).partition(b"\n")
            buffer[:] = rest
            self._line(conn, line)
        if len(buffer) >= protocol.MAX_LINE:
            _send(conn, f"error: a line of more than {protocol.MAX_LINE} bytes")
            self._drop(sel, conn)

    def _line(self, conn, raw: bytes) -> None:
        try:
            command = protocol.parse(raw.decode("ascii"))
        except UnicodeDecodeError:
            _send(conn, "error: a line of ASCII text, please")
            return
        except HandCommandError as e:
            _send(conn, f"error: {e}")
            return
        if command.verb == "wait":
            with self.server.lock:
                target = self.server.cf.t + command.numbers[0]
            self._waits.append((conn, target, time.monotonic() + WAIT_WALL_LIMIT_S))
            return
        try:
            _send(conn, self._do(command))
        except HandError as e:
            _send(conn, f"error: {e}")

    def _do(self, command: Command) -> str:
        n = command.numbers
        if command.verb == "help":
            return f"ok {protocol.HELP}"
        server = self.server
        if command.verb == "where":
            return server.where().line()
        if command.verb == "place":
            server.place(n[:3], *n[3:4], *n[4:6])
        elif command.verb == "tilt":
            server.tilt(*n)
        elif command.verb == "down":
            server.put_down()
        elif command.verb == "carry":
            seconds = server.carry(np.reshape(n[1:], (-1, 3)), n[0])
            return f"ok carrying, there in {seconds:.3f} s"
        return server.where().line()

    def _answer_waits(self) -> None:
        if not self._waits:
            return
        now_sim, now_wall, still = self.server.cf.t, time.monotonic(), []
        for conn, target, deadline in self._waits:
            if now_sim >= target:
                _send(conn, f"ok t={now_sim:.4f}")
            elif now_wall > deadline:
                _send(conn, f"error: wait: the simulated clock did not get there within "
                            f"{WAIT_WALL_LIMIT_S:g} s (is the mock running at --speed 0?)")
            else:
                still.append((conn, target, deadline))
        self._waits = still


def _send(conn, text: str) -> None:
    try:
        conn.sendall((text + "\n").encode("ascii", "replace"))
    except OSError:
        pass  # the client is gone: its connection is dropped when next read
