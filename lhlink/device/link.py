"""A cflib connection with timeouts and one-line errors, and synchronous parameter access.

cflib's ``SyncCrazyflie`` waits forever when nothing answers; here every wait
has a timeout and every failure says what to check.
"""
from __future__ import annotations

import os
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crtp.crtpstack import CRTPPacket

from lhlink.protocol.crtp import LINK_TAKEN, Platform, Port

from ..errors import LhlinkError
from .timeouts import CONNECT_TIMEOUT_S, OPERATION_TIMEOUT_S

_drivers_ready = False


class DeviceError(LhlinkError):
    """A link or device problem, with what to check."""


def _init_drivers() -> None:
    global _drivers_ready
    if not _drivers_ready:
        cflib.crtp.init_drivers()
        _drivers_ready = True


class Device:
    """A connected Crazyflie: cflib's object plus timed, checked operations."""

    def __init__(self, cf: Crazyflie, uri: str, timeout_s: float):
        self.cf = cf
        self.uri = uri
        self.timeout_s = timeout_s
        self.lost = threading.Event()
        self.lost_reason = ""
        cf.connection_lost.add_callback(self._on_lost)

    def _on_lost(self, uri, message):
        self.lost_reason = str(message).splitlines()[0] if message else "link lost"
        self.lost.set()

    def check_link(self) -> None:
        if self.lost.is_set():
            raise DeviceError(f"{self.uri}: connection lost ({self.lost_reason})")

    def has_param(self, name: str) -> bool:
        group, short = name.split(".")
        toc = self.cf.param.toc.toc
        return group in toc and short in toc[group]

    def has_log(self, name: str) -> bool:
        group, short = name.split(".")
        toc = self.cf.log.toc.toc
        return group in toc and short in toc[group]

    def require(self, params=(), logs=(), memories=()) -> None:
        """Refuse firmware that lacks what an operation needs, naming it."""
        self.check_link()  # a lost link empties cflib's tables: that is not missing firmware
        missing = [p for p in params if not self.has_param(p)]
        missing += [v for v in logs if not self.has_log(v)]
        types = {m.type for m in self.cf.mem.mems}
        missing += [f"memory type 0x{t:02X}" for t in memories if t not in types]
        if missing:
            raise DeviceError(f"{self.uri}: the firmware lacks {', '.join(missing)}; is it a "
                              "Lighthouse/uSD build with the decks attached?")

    def get(self, name: str) -> float:
        self.check_link()
        return float(self.cf.param.get_value(name))

    def set(self, name: str, value) -> float:
        """Set a parameter and wait for the Crazyflie's answer; returns the value it now holds."""
        self.check_link()
        group, short = name.split(".")
        done = threading.Event()
        seen = {}

        def updated(full_name, new_value):
            seen["value"] = new_value
            done.set()

        self.cf.param.add_update_callback(group=group, name=short, cb=updated)
        try:
            self.cf.param.set_value(name, value)
            if not done.wait(self.timeout_s):
                self.check_link()
                raise DeviceError(f"{self.uri}: no answer setting {name} within {self.timeout_s:g} s")
        finally:
            self.cf.param.remove_update_callback(group=group, name=short, cb=updated)
        return float(seen["value"])

    def wait(self, event: threading.Event, what: str, timeout_s: float | None = None) -> None:
        if not event.wait(self.timeout_s if timeout_s is None else timeout_s):
            self.check_link()
            raise DeviceError(f"{self.uri}: no answer {what} within "
                              f"{self.timeout_s if timeout_s is None else timeout_s:g} s")

    def firmware_tag(self) -> str | None:
        """The firmware's version tag (``V_STAG``: ``2026.08``, ``2021.03 +12``) as the platform
        port's version channel reports it (``platformservice.c``; cflib does not ask), None
        when no answer comes in time (a firmware without the command)."""
        self.check_link()
        done, found = threading.Event(), {}

        def received(pk) -> None:
            if pk.data and pk.data[0] == Platform.VERSION_GET_FIRMWARE:
                found["tag"] = bytes(pk.data[1:]).split(b"\0")[0].decode("ascii", "replace")
                done.set()

        self.cf.add_header_callback(received, Port.PLATFORM, Platform.VERSION)
        try:
            pk = CRTPPacket()
            pk.set_header(Port.PLATFORM, Platform.VERSION)
            pk.data = (Platform.VERSION_GET_FIRMWARE,)
            self.cf.send_packet(pk, expected_reply=(Platform.VERSION_GET_FIRMWARE,))
            done.wait(self.timeout_s)
        finally:
            self.cf.remove_header_callback(received, Port.PLATFORM, Platform.VERSION)
        return found.get("tag")

    def refresh_memories(self) -> None:
        done = threading.Event()
        self.cf.mem.refresh(done.set)
        self.wait(done, "listing memories")

    def memory(self, mem_type: int):
        found = [m for m in self.cf.mem.mems if m.type == mem_type]
        return found[0] if found else None


def toc_cache_dir() -> str:
    """Where cflib keeps downloaded TOCs between connections (``$XDG_CACHE_HOME/lhlink/toc``)."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    path = base / "lhlink" / "toc"
    path.mkdir(parents=True, exist_ok=True)
    return str(path)


@contextmanager
def connect(uri: str, timeout_s: float = CONNECT_TIMEOUT_S, op_timeout_s: float = OPERATION_TIMEOUT_S,
            cache_dir: str | None = None):
    """Open a link and wait for the TOCs and parameter values, or fail in one line."""
    _init_drivers()
    cf = Crazyflie(rw_cache=cache_dir or toc_cache_dir())
    ready, failed = threading.Event(), {}

    def on_failed(link_uri, message):
        failed["message"] = str(message)
        ready.set()

    console_tail = [""]  # the mock's line comes in 30-byte packets

    def on_console(text):
        console_tail[0] = (console_tail[0] + text)[-2 * len(LINK_TAKEN):]
        if LINK_TAKEN in console_tail[0]:
            on_failed(uri, "another client is connected to it; it serves one link at a time")

    heard = [time.monotonic()]

    def on_packet(pk):
        heard[0] = time.monotonic()

    cf.fully_connected.add_callback(lambda link_uri: ready.set())
    cf.connection_failed.add_callback(on_failed)
    cf.console.receivedChar.add_callback(on_console)
    cf.packet_received.add_callback(on_packet)
    try:
        cf.open_link(uri)
    except Exception as e:  # cflib raises bare Exceptions for driver problems
        raise DeviceError(_explain(uri, str(e))) from None
    if not _wait_while_heard(ready, heard, timeout_s):
        cf.close_link()
        raise DeviceError(f"{uri}: no answer within {timeout_s:g} s; is the Crazyflie on, in "
                          "range and on this address/channel?")
    cf.console.receivedChar.remove_callback(on_console)
    cf.packet_received.remove_callback(on_packet)
    if "message" in failed:
        cf.close_link()
        raise DeviceError(_explain(uri, failed["message"]))
    device = Device(cf, uri, op_timeout_s)
    try:
        yield device
    finally:
        cf.close_link()


def _wait_while_heard(ready: threading.Event, heard: list[float], timeout_s: float) -> bool:
    """Wait for ``ready`` until ``timeout_s`` pass with nothing heard (``heard[0]``: when the
    last packet came): a first connection's table download is a thousand round trips, which a
    busy machine can stretch far past any fixed limit while the Crazyflie is answering."""
    while not ready.is_set():
        left = timeout_s - (time.monotonic() - heard[0])
        if left <= 0:
            return False
        ready.wait(min(left, 1.0))
    return True


def _explain(uri: str, message: str) -> str:
    first = message.strip().splitlines()[0] if message.strip() else "unknown error"
    lower = message.lower()
    if "another client" in lower:
        return f"{uri}: {first}"
    if "crazyradio" in lower or "dongle" in lower:
        return f"{uri}: no Crazyradio found; plug it in and check its USB permissions ({first})"
    if "no driver" in lower or "malformed uri" in lower:
        return f"{uri}: not a link cflib knows (radio://, usb://, serial://, udp://)"
    if "connection refused" in lower:
        return f"{uri}: nothing listens there (connection refused); is the mock running on that port?"
    if uri.startswith("usb://") and "could not open" in lower:
        return f"{uri}: no Crazyflie on USB; plug it in and check its USB permissions"
    if "serial" in lower and "pyserial" in lower:
        return f"{uri}: serial links need pyserial installed ({first})"
    return f"{uri}: cannot connect ({first})"
