"""The mock's UDP endpoint: one CRTP packet per datagram, as cflib's UDP driver speaks.

A thread receives requests, lets the simulated Crazyflie answer them, moves
simulated time on with the wall clock (times ``speed``), and sends replies and
log data through an emulated link: a packets-per-second cap, latency each
way, a loss probability for memory-read replies (cflib's UDP driver resends
nothing, so losing other packets would stall cflib itself) and a scheduled
disconnect. Bound to loopback by default.
"""
from __future__ import annotations

import heapq
import itertools
import selectors
import shutil
import socket
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lhlink.protocol.crtp import Mem, Packet, Port

from .crazyflie import SimCrazyflie
from .scene import DEFAULT_SCENE, SCENES, Scene, load

BASE_PORT = 19850
DEFAULT_CARD_CONFIG = SCENES / "config.txt"
LINK_BURST = 4  # packets the rate-capped link may send back to back after a pause
IDLE_WAKE_S = 0.005  # simulated time moves on at least this often (requests wake it at once)


@dataclass
class LinkSettings:
    rate_pkts_s: float | None = None  # cap on packets the mock sends per second
    latency_ms: float = 0.0  # each way
    read_loss: float = 0.0  # probability of losing one memory-read reply
    disconnect_after_reads: int | None = None  # stop answering after this many memory reads
    seed: int = 0


class MockServer:
    def __init__(self, scene: Scene | None = None, card: Path | str | None = None,
                 port: int = BASE_PORT, host: str = "127.0.0.1",
                 link: LinkSettings | None = None, speed: float = 1.0,
                 state: Path | str | None = None):
        """``card`` stands in for the uSD card (a temporary folder if None); ``state`` holds the
        Crazyflie's storage (persistent parameters, flashed geometry, radio config), by default
        ``CARD.state`` beside a given card, in memory only for a temporary one."""
        self.scene = scene or load(DEFAULT_SCENE)
        self._tmp = None
        if card is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="lhlink-card-")
            card = self._tmp.name
        elif state is None:
            state = Path(card).with_name(Path(card).name + ".state")
        self.card = Path(card)
        self.card.mkdir(parents=True, exist_ok=True)
        if not (self.card / "config.txt").exists():
            shutil.copy(DEFAULT_CARD_CONFIG, self.card / "config.txt")  # a fresh card, ready to log
        self.cf = SimCrazyflie(self.scene, self.card, state)
        self.link = link or LinkSettings()
        self.speed = speed
        self.host, self.port = host, port
        self._rng = np.random.default_rng(self.link.seed)
        self._queue: list = []  # (release wall time, seq, packet bytes, address)
        self._seq = itertools.count()
        self._peer = None
        self._reads = 0
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread = None
        self._sock = None
        self._tokens = 0.0  # the link's packet budget: a token bucket refilled at the rate cap
        self._refilled = time.monotonic()

    @property
    def uri(self) -> str:
        return f"udp://{self.host}:{self.port}"

    @property
    def disconnected(self) -> bool:
        n = self.link.disconnect_after_reads
        return n is not None and self._reads >= n

    def start(self) -> "MockServer":
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.host, self.port))
        self.port = self._sock.getsockname()[1]
        self._sock.setblocking(False)
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"lhlink-mock-{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)
        if self._sock:
            self._sock.close()
        with self.lock:
            if self.cf.usd.logging:
                self.cf.usd.set_logging(0, self.cf.cf_us(self.cf.t))

    def __enter__(self) -> "MockServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if self._tmp:
            self._tmp.cleanup()

    def sim_time(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._sock, selectors.EVENT_READ)
        latency = self.link.latency_ms / 1000
        while not self._stop.is_set():
            timeout = IDLE_WAKE_S
            if self._queue:  # wake up when the next packet is due and the link may send it
                due = self._queue[0][0] - time.monotonic()
                if self.link.rate_pkts_s:
                    due = max(due, (1 - self._tokens) / self.link.rate_pkts_s)
                timeout = max(0.0, min(timeout, due))
            for _ in sel.select(timeout):
                self._receive(latency)
            with self.lock:
                self.cf.advance(self.sim_time())
                for pk in self.cf.outbox:
                    if self._peer is not None:
                        self._enqueue(pk, self._peer, latency)
                self.cf.outbox.clear()
            self._send_due()
        sel.close()

    def _receive(self, latency: float) -> None:
        while True:
            try:
                raw, address = self._sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not raw or self.disconnected:
                continue
            pk = Packet.from_bytes(raw)
            if raw != b"\xff":  # the scan probe is not a client
                self._peer = address
            # latency on the way in: the request is seen later; the reply inherits it
            with self.lock:
                replies = self.cf.handle(pk)
            for reply in replies:
                if reply.port == Port.MEM and reply.channel == Mem.READ:
                    self._reads += 1
                    if self.link.read_loss and self._rng.random() < self.link.read_loss:
                        continue
                self._enqueue(reply, address, 2 * latency)

    def _enqueue(self, pk: Packet, address, delay: float) -> None:
        heapq.heappush(self._queue, (time.monotonic() + delay, next(self._seq), pk.to_bytes(), address))

    def _send_due(self) -> None:
        now = time.monotonic()
        rate = self.link.rate_pkts_s
        if rate:
            self._tokens = min(LINK_BURST, self._tokens + (now - self._refilled) * rate)
            self._refilled = now
        while self._queue and self._queue[0][0] <= now:
            if rate:
                if self._tokens < 1:
                    return  # the link's budget is spent: the rest waits its turn
                self._tokens -= 1
            _, _, raw, address = heapq.heappop(self._queue)
            if self.disconnected:
                continue
            try:
                self._sock.sendto(raw, address)
            except OSError:
                pass
