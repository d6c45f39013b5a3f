"""The client of a mock's hand (``lhlink mock --control``): move the simulated body from here.

:class:`HandClient` speaks :mod:`lhlink.protocol.hand` over loopback TCP and
offers what ``MockServer`` offers in-process (``place``, ``carry``, ``tilt``,
``put_down``, ``where``, ``wait``), so a procedure that needs a person to move
the Crazyflie (``geometry estimate``) can run unattended against a mock.
"""
from __future__ import annotations

import ipaddress
import socket
from urllib.parse import urlsplit

from lhlink.protocol import hand as protocol
from lhlink.protocol.hand import Command, Where

from .link import DeviceError

CONNECT_TIMEOUT_S = 2.0
ANSWER_TIMEOUT_S = 70.0  # above the mock's own limit on a wait (60 s of wall time)


class HandClient:
    """A connection to a mock's hand at ``host:port``; DeviceError for anything that fails."""

    def __init__(self, host: str, port: int, timeout_s: float = CONNECT_TIMEOUT_S):
        self.where_to = f"{host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as e:
            raise DeviceError(f"hand at {self.where_to}: cannot connect ({e.strerror or e}); "
                              "is the mock running with --control?") from None
        self._file = self._sock.makefile("r", encoding="ascii", errors="replace", newline="\n")
        try:
            greeting = self._read_line()  # within the connect timeout: another service says nothing
        except DeviceError:
            self.close()
            raise
        self._sock.settimeout(ANSWER_TIMEOUT_S)
        if greeting != protocol.GREETING:
            self.close()
            raise DeviceError(f"hand at {self.where_to}: not a mock's hand (it said "
                              f"{greeting[:40]!r})")

    def close(self) -> None:
        self._file.close()
        self._sock.close()

    def __enter__(self) -> "HandClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_line(self) -> str:
        try:
            line = self._file.readline(protocol.MAX_LINE)
        except OSError as e:
            raise DeviceError(f"hand at {self.where_to}: no answer ({e})") from None
        if not line:
            raise DeviceError(f"hand at {self.where_to}: the connection closed")
        return line.strip()

    def ask(self, command: Command) -> str:
        """Send one command; its ``ok`` answer (an ``error:`` answer raises DeviceError)."""
        try:
            self._sock.sendall((command.line() + "\n").encode("ascii"))
        except OSError as e:
            raise DeviceError(f"hand at {self.where_to}: cannot send ({e.strerror or e})") from None
        answer = self._read_line()
        if not answer.startswith("ok"):
            raise DeviceError(f"hand at {self.where_to}: {command.verb}: {answer}")
        return answer

    def place(self, position, yaw_deg: float = 0.0, roll_deg: float = 0.0,
              pitch_deg: float = 0.0) -> None:
        self.ask(Command("place", (*position, yaw_deg, roll_deg, pitch_deg)))

    def carry(self, path, speed_m_s: float = 0.5) -> float:
        answer = self.ask(Command("carry", (speed_m_s, *[v for point in path for v in point])))
        return float(answer.split()[-2])  # "ok carrying, there in T s"

    def tilt(self, roll_deg: float, pitch_deg: float) -> None:
        self.ask(Command("tilt", (roll_deg, pitch_deg)))

    def put_down(self) -> None:
        self.ask(Command("down"))

    def where(self) -> Where:
        return protocol.parse_where(self.ask(Command("where")))

    def wait(self, seconds: float) -> float:
        return float(self.ask(Command("wait", (seconds,))).split("t=", 1)[1])


def hand_near(uri: str) -> HandClient | None:
    """The hand of the mock at a loopback ``udp://`` URI, if it serves one on the same port
    number over TCP (``lhlink mock --control`` without a port); None for any other link."""
    parts = urlsplit(uri)
    if parts.scheme != "udp" or parts.hostname is None or parts.port is None:
        return None
    try:
        if not ipaddress.ip_address(parts.hostname).is_loopback:
            return None
    except ValueError:
        if parts.hostname != "localhost":
            return None
    try:
        return HandClient(parts.hostname, parts.port, timeout_s=0.5)
    except DeviceError:
        return None
