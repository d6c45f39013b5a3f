"""The air between virtual Crazyradios and mock Crazyflies: channels, addresses, round trips, loss.

A mock that listens on a radio channel announces itself in the air folder
(``$LHLINK_AIR``, by default ``lhlink-air-UID`` in the temporary folder): one
small JSON file naming its channel, data rate, address, the loopback UDP
port of its radio chip and the conditions of the air around it (virtual
serial ports are listed there too, :mod:`lhlink.radio.uart`). A dongle in
any process of the same user reads the folder to know who hears a packet on
its channel and address; nobody else gets it, as on a real radio.

One transmission attempt, as the dongle sees it: the packet may be lost on
the way up (the Crazyflie never hears it), the Crazyflie's radio chip
answers with its ACK at once, the ACK may be lost on the way down (the chip
did hear the packet and moved on), and the attempt takes the round trip
whatever happens. Loss is decided on the dongle's side with a seeded
generator, so a run can be repeated.

On the wire between the processes (loopback UDP), an attempt is
``seq:u32, flags:u8, datarate:u8, channel:u8, address:5 bytes, payload`` and
the answer ``seq:u32, payload`` (the ACK payload; a listener that does not
answer is a Crazyflie that heard nothing).
"""
from __future__ import annotations

import json
import os
import re
import struct
import sys
import tempfile
import threading
from dataclasses import asdict, dataclass
from pathlib import Path

from lhlink.protocol import output

DATARATES = {"250K": 0, "1M": 1, "2M": 2}
DEFAULT_RTT_MS = 2.0
"""One attempt's round trip: a Crazyradio PA on USB full speed moves one bulk OUT and one bulk
IN transfer per packet, each in its own 1 ms frame, so cflib gets about 500 packets a second
(cflib's own radio bandwidth system test expects more than 450)."""
AIR_ENV = "LHLINK_AIR"
HEADER = struct.Struct("<IBBB5s")
REPLY = struct.Struct("<I")
NO_ACK = 0x01  # flags: a broadcast, no ACK expected


@dataclass(frozen=True)
class RadioAddress:
    """Where a Crazyflie listens: ``channel/datarate/address``, as in a ``radio://`` URI."""

    channel: int = 80
    datarate: int = DATARATES["2M"]
    address: bytes = b"\xe7" * 5

    @classmethod
    def parse(cls, text: str) -> "RadioAddress":
        """``80/2M/E7E7E7E7E7`` (data rate and address optional, as cflib reads a URI)."""
        m = re.fullmatch(r"(\d+)(?:/(250K|1M|2M)(?:/([0-9A-Fa-f]{1,10}))?)?", text.strip())
        if not m or not 0 <= int(m.group(1)) <= 125:
            raise ValueError(f"{text!r}: not CHANNEL[/250K|1M|2M[/ADDRESS]] (channel 0-125, "
                             "address up to 10 hex digits)")
        address = bytes.fromhex(f"{m.group(3) or 'E7E7E7E7E7':0>10}")
        return cls(int(m.group(1)), DATARATES[m.group(2) or "2M"], address)

    def with_address_offset(self, k: int) -> "RadioAddress":
        """The k-th next address (a swarm at consecutive addresses on one channel)."""
        value = int.from_bytes(self.address, "big") + k
        return RadioAddress(self.channel, self.datarate, (value % (1 << 40)).to_bytes(5, "big"))

    def __str__(self) -> str:
        rate = {v: k for k, v in DATARATES.items()}[self.datarate]
        return f"{self.channel}/{rate}/{self.address.hex().upper()}"

    def uri(self, dongle: int = 0) -> str:
        return f"radio://{dongle}/{self}"


@dataclass(frozen=True)
class AirConditions:
    """The air around one Crazyflie, as its dongles experience it."""

    rtt_ms: float = DEFAULT_RTT_MS  # per attempt, ACK or not
    loss_up: float = 0.0  # probability an attempt's packet is not heard
    loss_down: float = 0.0  # probability its ACK is not heard


@dataclass(frozen=True)
class Listener:
    radio: RadioAddress
    port: int  # loopback UDP port of the mock's radio chip
    conditions: AirConditions
    pid: int


SWITCH_INTERVAL_S = 0.0005
_switch = {"users": 0, "previous": None}
_switch_lock = threading.Lock()


def shorten_thread_switch(on: bool) -> None:
    """While a radio end (a mock's radio chip, or a virtual dongle) lives in this process, the
    interpreter hands the GIL over every 0.5 ms instead of 5: a radio round trip is shorter than
    the default switch, and the other end may wait on whatever else computes here (the
    simulation, cflib). Counted, so the default comes back when the last end goes."""
    with _switch_lock:
        if on:
            if _switch["users"] == 0:
                _switch["previous"] = sys.getswitchinterval()
                sys.setswitchinterval(min(SWITCH_INTERVAL_S, _switch["previous"]))
            _switch["users"] += 1
        elif _switch["users"] > 0:
            _switch["users"] -= 1
            if _switch["users"] == 0:
                sys.setswitchinterval(_switch["previous"])


def air_folder() -> Path:
    folder = os.environ.get(AIR_ENV) or Path(tempfile.gettempdir()) / f"lhlink-air-{os.getuid()}"
    return Path(folder)


def announce(radio: RadioAddress, port: int, conditions: AirConditions) -> Path:
    """Tell every dongle that a Crazyflie listens at ``radio``; returns the file to remove after."""
    path = air_folder() / f"radio-{os.getpid()}-{port}.json"
    record = {"channel": radio.channel, "datarate": radio.datarate, "address": radio.address.hex(),
              "port": port, "pid": os.getpid(), "conditions": asdict(conditions)}
    return listed(path, record)


def listed(path: Path, record: dict) -> Path:
    """Put ``record`` in the air folder as ``path``: whole (a dongle never reads half a file),
    replacing one a process of the same number left, never through a symlink."""
    return output.write(path, json.dumps(record), force=True)


def withdraw(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


def listeners() -> list[Listener]:
    """Every Crazyflie announced in the air folder whose process still runs."""
    found = []
    folder = air_folder()
    for path in sorted(folder.glob("radio-*.json")) if folder.is_dir() else []:
        try:
            r = json.loads(path.read_text())
            radio = RadioAddress(int(r["channel"]), int(r["datarate"]), bytes.fromhex(r["address"]))
            listener = Listener(radio, int(r["port"]), AirConditions(**r["conditions"]), int(r["pid"]))
        except (OSError, ValueError, KeyError, TypeError):
            continue  # being written, or not ours
        if alive(listener.pid):
            found.append(listener)
    return found


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def encode_attempt(seq: int, radio: RadioAddress, payload: bytes, no_ack: bool = False) -> bytes:
    return HEADER.pack(seq, NO_ACK if no_ack else 0, radio.datarate, radio.channel, radio.address) \
        + bytes(payload)


def decode_attempt(raw: bytes) -> tuple[int, RadioAddress, bytes, bool]:
    seq, flags, datarate, channel, address = HEADER.unpack_from(raw)
    return seq, RadioAddress(channel, datarate, address), raw[HEADER.size:], bool(flags & NO_ACK)
