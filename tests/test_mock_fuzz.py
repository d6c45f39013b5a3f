"""The mock survives any datagram, as a Crazyflie keeps answering whatever the link brings.

Seeded: thousands of datagrams of every port and channel, lengths 0-64, a valid header byte
and a hostile body (random bytes, or IEEE NaN and infinity where floats are read), sent to a
running mock; then cflib must still connect, read a parameter and receive log data from it.
No packet longer than CRTP's is ever answered, and a flood from many sources while another
client holds the link gets one bounded budget of "link taken" replies, not one per source.
"""
from __future__ import annotations

import socket
import struct

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger
from hypothesis import given
from hypothesis import strategies as st

from lhlink.mock.health import Health
from lhlink.mock.server import BUSY_BURST, MockServer
from lhlink.protocol.crtp import LINK_TAKEN, MAX_PAYLOAD, Packet
from lhlink.protocol.errors import FormatError
from support import ManualClock

DATAGRAMS = 6000
HOSTILE_FLOATS = struct.pack("<4f", float("nan"), float("inf"), -float("inf"), 3.4e38)


def _datagrams(rng: np.random.Generator):
    for _ in range(DATAGRAMS):
        port, channel = int(rng.integers(16)), int(rng.integers(4))
        header = (port << 4) | 0x0C | channel
        length = int(rng.integers(0, 64))
        if rng.random() < 0.3:  # commands whose floats the Crazyflie reads: NaN, inf, huge
            body = bytes(rng.integers(0, 256, 2, dtype=np.uint8)) + HOSTILE_FLOATS * 4
            body = body[:length]
        else:
            body = bytes(rng.integers(0, 256, length, dtype=np.uint8))
        yield bytes([header]) + body


def test_the_mock_keeps_answering_after_thousands_of_hostile_datagrams(tmp_path):
    cflib.crtp.init_drivers()
    with MockServer(port=0, card=tmp_path / "card") as mock:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(10)
            for k, datagram in enumerate(_datagrams(np.random.default_rng(16))):
                sock.sendto(datagram, ("127.0.0.1", mock.port))
                if k % 20 == 19:  # an echo after every 20: each is handled, none dropped unread
                    token = bytes([0xFC]) + struct.pack("<I", k)  # link control, echo channel
                    sock.sendto(token, ("127.0.0.1", mock.port))
                    while sock.recv(64) != token:
                        pass
        assert all(thread.is_alive() for thread in mock._threads)
        with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "cache"))) as scf:
            assert float(scf.cf.param.get_value("pid_rate.pitch_kp")) > 0
            config = LogConfig("after", period_in_ms=10)
            config.add_variable("stateEstimate.x", "float")
            with SyncLogger(scf, config) as logger:
                samples = [entry for _, entry in zip(range(10), logger)]
        assert len(samples) == 10 and all(np.isfinite(s[1]["stateEstimate.x"]) for s in samples)


def test_a_packet_the_simulation_fails_on_is_dropped_and_the_mock_answers_the_next(tmp_path, capfd):
    with MockServer(port=0, card=tmp_path / "card") as mock:
        answer = mock.cf.handle

        def failing(pk):
            if pk.port == 13:
                raise ValueError("a bug of the mock's")
            return answer(pk)

        mock.cf.handle = failing
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(10)
            for _ in range(3):
                sock.sendto(bytes([0xDC, 1, 2]), ("127.0.0.1", mock.port))  # port 13: fails
            token = bytes([0xFC, 7, 7])
            sock.sendto(token, ("127.0.0.1", mock.port))  # the echo still comes back
            assert sock.recv(64) == token
        assert all(thread.is_alive() for thread in mock._threads)
        assert sum(mock.health.dropped_packets.values()) == 3  # each counted,
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if "lhlink mock: dropped" in line]
    assert len(lines) == 1, err  # told once
    assert "dropped a packet on port 13" in lines[0] and "a bug of the mock's" in lines[0]


@pytest.fixture
def told(tmp_path):
    """A running mock whose health lines are kept: (mock, lines); stopped whatever the test does."""
    lines = []
    with MockServer(port=0, card=tmp_path / "card", health=Health(lines.append)) as mock:
        yield mock, lines


def _answers_until(sock, token: bytes) -> list[bytes]:
    """Every datagram the mock sends back before the echo of ``token``."""
    got = []
    while (raw := sock.recv(256)) != token:
        got.append(raw)
    return got


def test_no_header_with_a_payload_longer_than_crtp_stops_or_is_answered(told):
    """Issue 27: ``0xd0`` and 31 zero bytes (platform, SET_CONT_WAVE, echoed whole) stopped the
    mock. The firmware's packets hold 30 bytes after the header (crtp.h, CRTP_MAX_DATA_SIZE):
    longer ones, on any port and channel, are dropped before the Crazyflie sees them."""
    mock, lines = told
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(10)
        for header in range(256):
            for body in (bytes(MAX_PAYLOAD + 1), bytes(range(63))):
                sock.sendto(bytes([header]) + body, ("127.0.0.1", mock.port))
            token = bytes([0xFC]) + struct.pack("<I", header)  # each handled, none dropped unread
            sock.sendto(token, ("127.0.0.1", mock.port))
            assert _answers_until(sock, token) == []
    assert all(thread.is_alive() for thread in mock._threads)
    assert mock.health.dropped_packets == {"bytes that are no CRTP packet": 2 * 256}
    assert len(lines) == 1 and f"CRTP payload of {MAX_PAYLOAD + 1} bytes exceeds" in lines[0]


@given(st.binary(min_size=1, max_size=64))
def test_a_crtp_packet_longer_than_its_payload_cannot_be_made(raw):
    if len(raw) > MAX_PAYLOAD + 1:
        with pytest.raises(FormatError, match=f"exceeds {MAX_PAYLOAD}"):
            Packet.from_bytes(raw)
        return
    pk = Packet.from_bytes(raw)
    out = pk.to_bytes()
    assert out[1:] == raw[1:] and out[0] >> 4 == raw[0] >> 4 and out[0] & 3 == raw[0] & 3


def test_the_link_taken_reply_has_one_budget_for_every_source(tmp_path):
    """Issue 27: the "another client is connected" reply was limited per source address in a
    table cleared after 1000 of them, so spoofed sources got 68 bytes back for each byte sent.
    One budget for all: a burst of tellings, then one a second, however many sources (the
    mock's clock is the test's, so no time passes unless the test says so)."""
    clock = ManualClock(100.0)
    with MockServer(port=0, card=tmp_path / "card", clock=clock) as mock, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as owner:
        address = ("127.0.0.1", mock.port)
        owner.settimeout(10)
        owner.sendto(bytes([0xD1, 0]), address)  # the platform's protocol version: holds the link
        token = bytes([0xFC]) + b"owner"

        def flood(n: int) -> tuple[int, int]:
            """``n`` one-byte datagrams from ``n`` sources: (tellings, bytes) they got back."""
            sources = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
            try:
                for k, s in enumerate(sources):
                    s.sendto(b"\x00", address)  # the console port: a newcomer's first packet
                    if k % 20 == 19 or k == n - 1:  # answered once the mock has seen them
                        owner.sendto(token, address)
                        _answers_until(owner, token)
                back = b""
                for s in sources:
                    s.setblocking(False)
                    try:
                        while True:
                            back += Packet.from_bytes(s.recv(64)).data
                    except BlockingIOError:
                        pass
                return back.decode().count(LINK_TAKEN), len(back)
            finally:
                for s in sources:
                    s.close()

        told, sent_back = flood(300)
        assert told == BUSY_BURST  # not 300
        assert sent_back == BUSY_BURST * len(LINK_TAKEN + "\n")
        assert flood(50)[0] == 0  # the budget is spent, and no time has passed
        clock.t += 1.0  # one second later: one more telling, for all the sources together
        assert flood(50)[0] == 1
        assert all(thread.is_alive() for thread in mock._threads)
