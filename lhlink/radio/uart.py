"""The Crazyflie's UART as a virtual serial port: CPX frames on a pty, for cflib's ``serial://``.

cflib's serial driver speaks CPX over UART (``cflib/cpx/transports.py``):
frames ``0xFF, length, data, XOR checksum`` where data is a two-byte CPX
header (targets and last-packet flag, function and version) and the
payload; ``0xFF 0x00`` is the sync and the clear-to-send each side sends
once it is ready for the next frame. The driver opens the port, waits for
the Crazyflie's ``0xFF 0x00``, answers with its own, then sends CRTP packets
as CPX function 3 to the STM32. Here the Crazyflie's end is a pty's master
side; the port's slave side (``/dev/pts/N``) is what a client opens. As
``cpx_uart_transport.c`` does, the Crazyflie repeats its ``0xFF 0x00`` every
100 ms until the client's own arrives, then sends a frame whenever the
client is clear to receive. A client is present while it holds the port
open (the pty hangs up when the last holder closes it); the mock syncs again
with every client that opens the port, where a Crazyflie would need a reboot.

The port is listed for cflib's ``serial.tools.list_ports.comports()`` by the
same hook that installs virtual Crazyradios (:mod:`.install`), from a
file in the air folder naming it and its device.
"""
from __future__ import annotations

import json
import math
import os
import select
import time
import tty
from collections import deque
from pathlib import Path

from lhlink.protocol.crtp import Packet

from . import air

STM32, HOST = 1, 3  # CPX targets
CPX_SYSTEM, CPX_CRTP = 1, 3  # CPX functions
LAST_PACKET = 0x40
SYNC = b"\xff\x00"
SYNC_EVERY_S = 0.1  # cpx_uart_transport.c: vTaskDelay(100) between two sync attempts


def checksum(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


def frame(pk: Packet) -> bytes:
    """A CRTP packet from the STM32 to the host, as one CPX frame."""
    data = bytes([(STM32 << 3) | HOST | LAST_PACKET, CPX_CRTP]) + pk.to_bytes()
    head = bytes([0xFF, len(data)]) + data
    return head + bytes([checksum(head)])


class VirtualUart:
    """One pty standing in for the Crazyflie's UART; the mock's loop reads and ticks it."""

    def __init__(self, name: str, deliver):
        """``deliver(raw)`` hands the bytes of a CRTP packet from the client to the Crazyflie
        (which checks they are one)."""
        self.name = name
        self.deliver = deliver
        self.master, slave = os.openpty()
        tty.setraw(slave)  # binary from the start: no echo, no line discipline
        self.device = os.ttyname(slave)
        os.close(slave)  # held only by clients, so the pty hangs up when the last one leaves
        os.set_blocking(self.master, False)
        self._hangup = select.poll()
        self._hangup.register(self.master, select.POLLIN)
        self.client = False  # someone holds the port open
        self.synced = False  # ... and has sent its 0xFF 0x00
        self._rx = bytearray()
        self._tx: deque[bytes] = deque()
        self._clear_to_send = False
        self._synced_at = -math.inf
        self._listed: Path | None = None

    def fileno(self) -> int:
        return self.master

    def announce(self) -> None:
        self._listed = air.listed(air.air_folder() / f"serial-{os.getpid()}-{self.name}.json",
                                  {"name": self.name, "device": self.device, "pid": os.getpid()})

    def close(self) -> None:
        if self._listed:
            air.withdraw(self._listed)
        try:
            os.close(self.master)
        except OSError:
            pass

    @property
    def active(self) -> bool:
        """A client is there and in sync: what the Crazyflie sends goes to it."""
        return self.client and self.synced

    def send(self, pk: Packet) -> None:
        self._tx.append(frame(pk))
        self._flush()

    def readable(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # the pty hung up: the client closed the port
            self._gone()
            return
        if data:
            self._rx += data
            self._parse()
            self._flush()

    def tick(self) -> None:
        """Notice a client opening or leaving the port, and sync with a new one."""
        hung_up = any(events & select.POLLHUP for _, events in self._hangup.poll(0))
        if hung_up and self.client:
            self._gone()
        elif not hung_up and not self.client:
            self.client = True
        now = time.monotonic()
        if self.client and not self.synced and now - self._synced_at >= SYNC_EVERY_S:
            self._write(SYNC)
            self._synced_at = now

    def _gone(self) -> None:
        self.client = self.synced = self._clear_to_send = False
        self._rx.clear()
        self._tx.clear()
        self._synced_at = -math.inf

    def _parse(self) -> None:
        rx = self._rx
        while True:
            start = rx.find(0xFF)
            if start < 0:
                rx.clear()
                return
            del rx[:start]
            if len(rx) < 2:
                return
            size = rx[1]
            if size == 0:
                self.synced = self._clear_to_send = True  # the client is ready for our next frame
                del rx[:2]
                continue
            if len(rx) < size + 3:
                return
            head, data, check = bytes(rx[:2]), bytes(rx[2:2 + size]), rx[2 + size]
            del rx[:size + 3]
            self._write(SYNC)  # received, as the firmware's transport acknowledges every frame
            if checksum(head + data) != check or len(data) < 2:
                continue
            if data[0] & 0x07 == STM32 and data[1] & 0x3F == CPX_CRTP and len(data) > 2:
                self.deliver(data[2:])
            # CPX_SYSTEM (bridge on, client connected) needs nothing of the mock

    def _flush(self) -> None:
        while self._clear_to_send and self._tx:
            self._clear_to_send = False
            self._write(self._tx.popleft())

    def _write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except OSError:
            pass


def listed_ports() -> list[tuple[str, str]]:
    """``(name, device)`` of every virtual port announced by a running mock."""
    folder = air.air_folder()
    ports = []
    for path in sorted(folder.glob("serial-*.json")) if folder.is_dir() else []:
        try:
            r = json.loads(path.read_text())
            if air.alive(int(r["pid"])) and os.path.exists(r["device"]):
                ports.append((r["name"], r["device"]))
        except (OSError, ValueError, KeyError):
            continue
    return ports
