"""The mock survives any datagram, as a Crazyflie keeps answering whatever the link brings.

Seeded: thousands of datagrams of every port and channel, lengths 0-64, a valid header byte
and a hostile body (random bytes, or IEEE NaN and infinity where floats are read), sent to a
running mock; then cflib must still connect, read a parameter and receive log data from it.
"""
from __future__ import annotations

import socket
import struct

import cflib.crtp
import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger

from lhlink.mock.server import MockServer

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
            sock.sendto(bytes([0xDC, 1, 2]), ("127.0.0.1", mock.port))  # port 13: fails
            token = bytes([0xFC, 7, 7])
            sock.sendto(token, ("127.0.0.1", mock.port))  # the echo still comes back
            assert sock.recv(64) == token
        assert all(thread.is_alive() for thread in mock._threads)
    err = capfd.readouterr().err
    assert "dropped a packet on port 13" in err and "a bug of the mock's" in err
