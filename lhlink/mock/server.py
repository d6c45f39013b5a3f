"""The mock's endpoints: UDP (one CRTP packet per datagram, as cflib's UDP driver speaks) and
optionally a radio channel and address that virtual Crazyradios reach through the air
(:mod:`lhlink.radio`) and a virtual serial port for ``serial://`` (:mod:`lhlink.radio.uart`).

A thread receives requests, lets the simulated Crazyflie answer them, moves
simulated time on with the wall clock (times ``speed``), and sends replies and
log data through an emulated link: a packets-per-second cap, latency each
way, a loss probability for memory-read replies (cflib's UDP driver resends
nothing, so losing other packets would stall cflib itself) and a scheduled
disconnect. Bound to loopback by default.

With a radio, the Crazyflie's radio chip (:mod:`lhlink.radio.nrf`) answers each
packet heard in the air, and what the simulated Crazyflie sends waits in
the STM32's transmit queue (200 packets, as ``crtp.c``; log data that does
not fit is dropped) until the chip takes it, one for every packet heard.
While a radio client is active (a packet heard in the last second, as
``radiolink.c`` judges a connection) the Crazyflie talks on the radio.

The mock never stops answering: bytes that are no CRTP packet, a packet the
simulation fails on and a failing simulation step are each dropped alone,
counted and told once (:mod:`.health`), and so is falling behind real time.
A second client is told the link is taken within one budget for all sources
(a token bucket), so a flood from spoofed addresses gets a bounded answer.
"""
from __future__ import annotations

import heapq
import ipaddress
import itertools
import math
import os
import selectors
import socket
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from lhlink.protocol import output
from lhlink.protocol.crtp import LINK_TAKEN, Mem, Packet, Port
from lhlink.protocol.errors import FormatError
from lhlink.protocol.firmware import DATASET_BUILD, FIRMWARE_RELEASE

from .crazyflie import OFF, SimCrazyflie
from .hand import ControlChannel, Hand, HandError
from ..radio import air
from ..radio.nrf import RadioChip
from .health import Health
from .scene import DEFAULT_SCENE, SCENES, Scene, load
from .services import link as link_service
from ..radio.uart import VirtualUart

BASE_PORT = 19850
CARD_CONFIGS = {DATASET_BUILD: SCENES / "config.txt",
                FIRMWARE_RELEASE: SCENES / f"config-{FIRMWARE_RELEASE}.txt"}
"""A fresh card's config.txt, by build: what both Lighthouse methods log there (2021: the
dataset's crossing-beam set-up without the raw frames; 2026.08: the crossing beam's estimates
in estPosition and the EKF's sweeps in estSweepAngle), in a 4096-byte ring."""
LINK_BURST = 4  # packets the rate-capped link may send back to back after a pause
IDLE_WAKE_S = 0.005  # simulated time moves on at least this often (requests wake it at once)
UNSERVED_WAKE_S = 0.05
"""How often time moves on while no client is there (nobody to send log data and replies to:
a request wakes the loop at once, and one round catches up). Each wake-up costs more than its
share of the work: the simulation runs on a cache other processes have had meanwhile."""
SLICE_S = 0.002  # simulated seconds between two looks at the sockets
ROUND_S = 0.05  # simulated seconds one round covers at most before what it sent goes out
SCAN_PROBE = b"\xff"  # what cflib's UDP driver sends to find a Crazyflie, expecting any answer
CRTP_TX_QUEUE = 200  # crtp.c: the STM32's transmit queue
RADIO_ACTIVITY_S = 1.0  # radiolink.c: a radio link is connected while packets come this often
NRF_ANSWERS = {link_service.RESET_INIT}  # the radio chip's commands it answers with a packet
# A Crazyflie serves one link. Over UDP, which has no connections, the client using it keeps it
# until its socket is closed (seen directly for a client on this machine) or it has been
# silent this long (a connected cflib pings ten times a second)
OWNER_IDLE_S = 2.0
# Newcomers refused are told why within one budget for every source: at most this many
# times a second, after a burst (each telling is three console packets, 70 bytes)
BUSY_TELLS_PER_S = 1.0
BUSY_BURST = 3


class TokenBucket:
    """A budget of ``rate`` a second saved up to ``burst``: what a rate cap lets through."""

    def __init__(self, rate: float, burst: float, now: float, full: bool = False):
        self.rate, self.burst = rate, burst
        self.tokens = float(burst) if full else 0.0
        self._at = now

    def refill(self, now: float) -> None:
        self.tokens = min(self.burst, self.tokens + (now - self._at) * self.rate)
        self._at = now

    def take(self, now: float) -> bool:
        """Spend one if there is one (refilled up to ``now`` first)."""
        self.refill(now)
        if self.tokens < 1:
            return False
        self.tokens -= 1
        return True

    def wait_s(self) -> float:
        """Seconds until one is there."""
        return max(0.0, (1 - self.tokens) / self.rate)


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
                 state: Path | str | None = None, radio: air.RadioAddress | None = None,
                 conditions: air.AirConditions | None = None, safelink: bool = True,
                 serial: str | None = None, clock: Callable[[], float] = time.monotonic,
                 health: Health | None = None, control: int | None = None):
        """``card`` stands in for the uSD card (a temporary folder if None); ``state`` holds the
        Crazyflie's storage (persistent parameters, flashed geometry, radio config), by default
        ``CARD.state`` beside a given card, in memory only for a temporary one. ``radio`` makes
        the Crazyflie listen on that channel and address too, in ``conditions``' air; without
        ``safelink`` its radio chip predates safelink (cflib then resends on timers). ``serial``
        names a virtual serial port (a pty) where the Crazyflie's UART speaks CPX. ``clock``
        is the wall clock simulated time follows (seconds; a test may drive its own);
        ``health`` counts and tells what the mock dropped or skipped (:mod:`.health`);
        ``control`` a loopback TCP port (0: any free one) for the hand's control channel
        (:mod:`.hand`), served from ``start`` on."""
        self.scene = scene or load(DEFAULT_SCENE)
        self._tmp = None
        if card is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="lhlink-card-")
            card = self._tmp.name
        elif state is None:
            state = Path(card).with_name(Path(card).name + ".state")
        self.card = Path(card)
        self.card.mkdir(parents=True, exist_ok=True)
        if not os.path.lexists(self.card / "config.txt"):  # a fresh card, ready to log
            output.write(self.card / "config.txt", CARD_CONFIGS[self.scene.firmware].read_bytes())
        self.clock = clock
        self.health = health or Health()
        self.cf = SimCrazyflie(self.scene, self.card, state, self.health)
        self._usd_memory_id = self.cf.memories.of_type(Mem.TYPE_USD)[0]
        self.link = link or LinkSettings()
        self.speed = speed
        self.host, self.port = host, port
        self._rng = np.random.default_rng(self.link.seed)
        self._queue: list = []  # (release wall time, seq, packet bytes, address)
        self._seq = itertools.count()
        self._peer = None  # the client that owns the link: log data and console go there
        self._peer_heard = -math.inf
        self._peer_holds = False  # whether the owner has used the Crazyflie, not only its radio
        self._busy = TokenBucket(BUSY_TELLS_PER_S, BUSY_BURST, clock(), full=True)
        self._reads = 0
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._sock = None
        rate = self.link.rate_pkts_s  # the link's packet budget
        self._budget = TokenBucket(rate, LINK_BURST, clock()) if rate else None
        self._t0 = clock()
        self.radio = radio
        self.conditions = conditions or air.AirConditions()
        self._air_sock = None
        self._announced = None
        self._stm_txq: deque = deque()  # the STM32's transmit queue, while on the radio
        self._heard_at = -math.inf
        # syslink: what the radio chip passes on waits for the STM32 (the simulation's thread)
        self._stm_rxq: deque = deque()
        self.chip = RadioChip(self._stm_rxq.append, self._next_downlink, safelink) if radio else None
        self.serial_name = serial
        self.uart = None
        self.hand = Hand(self.cf)
        self._control_port = control
        self.control: ControlChannel | None = None

    @property
    def uri(self) -> str:
        return f"udp://{self.host}:{self.port}"

    @property
    def disconnected(self) -> bool:
        n = self.link.disconnect_after_reads
        return n is not None and self._reads >= n

    def open(self) -> None:
        """Bind the sockets and announce the radio, without a thread (a :class:`MockGroup`'s)."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.host, self.port))
        self.port = self._sock.getsockname()[1]
        self._sock.setblocking(False)
        if self.radio is not None:
            self._air_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._air_sock.bind(("127.0.0.1", 0))
            self._air_sock.setblocking(False)
            self._announced = air.announce(self.radio, self._air_sock.getsockname()[1], self.conditions)
            air.shorten_thread_switch(True)
        if self.serial_name is not None:
            self.uart = VirtualUart(self.serial_name, self._from_serial)
            self.uart.announce()
        self._t0 = self.clock()

    def start(self) -> "MockServer":
        if self._control_port is not None:  # bound first: a port taken leaves nothing running
            self.control = ControlChannel(self, self._control_port)
        try:
            self.open()
        except BaseException:
            if self.control is not None:
                self.control.stop()
            raise
        self._threads = start_threads([self], self._stop, f"lhlink-mock-{self.port}")
        if self.control is not None:
            self.control.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5)
        if self.control is not None:
            self.control.stop()
        self.close()

    # the hand (lhlink.mock.hand): the body moved while a client holds the link
    def place(self, position, yaw_deg: float = 0.0, roll_deg: float = 0.0,
              pitch_deg: float = 0.0) -> None:
        """Hold the Crazyflie still at ``position`` (m, the Lighthouse frame), turned and tilted
        so (degrees, Z-Y-X Euler angles)."""
        with self.lock:
            self.hand.place(position, yaw_deg, roll_deg, pitch_deg)

    def carry(self, path, speed_m_s: float = 0.5) -> float:
        """Carry it from where it is through ``path`` at ``speed_m_s``; the simulated seconds it
        takes (:meth:`wait` for them)."""
        with self.lock:
            return self.hand.carry(path, speed_m_s)

    def tilt(self, roll_deg: float, pitch_deg: float) -> None:
        with self.lock:
            self.hand.tilt(roll_deg, pitch_deg)

    def put_down(self) -> None:
        """Set it down on the floor below, level, and let go."""
        with self.lock:
            self.hand.put_down()

    def where(self):
        """The body's pose now and what holds it (:class:`lhlink.protocol.hand.Where`)."""
        with self.lock:
            return self.hand.where()

    def wait(self, seconds: float, timeout_s: float = 60.0) -> float:
        """Return once the simulated clock has gone ``seconds`` on (the simulated time then); a
        HandError if the wall clock's ``timeout_s`` pass first."""
        with self.lock:
            target = self.cf.t + seconds
        deadline = time.monotonic() + timeout_s
        while self.cf.t < target:
            if time.monotonic() > deadline or self._stop.is_set():
                raise HandError(f"wait: the simulated clock did not go {seconds:g} s on "
                                f"within {timeout_s:g} s")
            self._stop.wait(IDLE_WAKE_S)
        return self.cf.t

    def close(self) -> None:
        if self._sock:
            self._sock.close()
        if self._announced:
            air.withdraw(self._announced)
            self._announced = None
            air.shorten_thread_switch(False)
        if self._air_sock:
            self._air_sock.close()
        if self.uart:
            self.uart.close()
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
        return (self.clock() - self._t0) * self.speed

    @property
    def behind_count(self) -> int:
        """Episodes of the simulation falling behind real time (:meth:`.Health.pace`)."""
        return self.health.behind_count

    def check_pace(self) -> None:
        """How far behind real time the simulation is, once it has reached the time it was
        asked for (what the catching up itself took): told to ``health``."""
        lag_s = (self.sim_time() - self.cf.t) / self.speed if self.speed > 0 else 0.0
        self.health.pace(lag_s, self.cf.t)

    @property
    def radio_uri(self) -> str | None:
        return self.radio.uri() if self.radio else None

    @property
    def on_radio(self) -> bool:
        return self.clock() - self._heard_at < RADIO_ACTIVITY_S

    # the service loop's parts (see serve)
    def sockets(self) -> list:
        """What the simulation's loop listens to (the radio has a thread of its own: ``air_loop``)."""
        uart = self.uart if self.uart is not None and self.uart.client else None  # no hangups
        return [sock for sock in (self._sock, uart) if sock is not None]

    def readable(self, sock) -> None:
        if sock is self.uart:
            with self.lock:
                try:
                    self.uart.readable()
                except Exception as e:  # noqa: BLE001 - what the serial port brought, dropped alone
                    self.health.dropped("serial data the mock failed on", e)
        else:
            self._receive(self.link.latency_ms / 1000)

    def wake_in(self) -> float:
        """Seconds until this server needs the loop again (the next due packet, or a while)."""
        timeout = IDLE_WAKE_S if self._served() else UNSERVED_WAKE_S
        if self.sim_time() - self.cf.t > ROUND_S:
            return 0.0  # behind real time: the next round at once
        if self._queue:  # wake up when the next packet is due and the link may send it
            due = self._queue[0][0] - self.clock()
            if self._budget is not None:
                due = max(due, self._budget.wait_s())
            timeout = max(0.0, min(timeout, due))
        return timeout

    def _served(self) -> bool:
        """Whether a client is there: one heard on UDP within :data:`OWNER_IDLE_S`, on the radio,
        or on the serial port (or replies still queued for one)."""
        return (self._peer is not None and self.clock() - self._peer_heard <= OWNER_IDLE_S) \
            or self.on_radio or bool(self.uart is not None and self.uart.client) \
            or bool(self._queue)

    def advance_slice(self, target: float) -> bool:
        """One slice of simulated time towards ``target`` (and the radio's packets first);
        True once the Crazyflie is there. The simulation's parts hold their own failures; one
        that escapes them gives the slice up (told to ``health``), so time goes on."""
        with self.lock:
            self._handle_radio_packets()
            self.cf.watched = self._served()
            try:
                # a resting Crazyflie's slices are cheap: a round at once
                self.cf.advance(min(target, self.cf.t + (ROUND_S if self.cf.resting else SLICE_S)))
            except Exception as e:  # noqa: BLE001 - the server outlives any simulation failure
                self.health.failed("simulation", e, self.cf.t)
                self.cf.t = min(target, self.cf.t + SLICE_S)
            return self.cf.t >= target

    def flush(self) -> None:
        """What the Crazyflie sent meanwhile, on its way (serial, radio queue or UDP)."""
        with self.lock:
            try:
                self._pass_on_outbox()
            except Exception as e:  # noqa: BLE001 - those packets are lost, the link goes on
                self.health.dropped("packets the Crazyflie sent, as the mock failed to pass them on", e)
            self.cf.outbox.clear()
        self.send_due()

    def _pass_on_outbox(self) -> None:
        if self.uart is not None:
            self.uart.tick()
        if self.uart is not None and self.uart.active:
            for pk in self.cf.outbox:
                self.uart.send(pk)
        elif self.on_radio:
            for pk in self.cf.outbox:  # log data and console: dropped when the queue is full
                if len(self._stm_txq) < CRTP_TX_QUEUE:
                    self._stm_txq.append(pk)
        elif self._peer is not None:
            for pk in self.cf.outbox:
                self._enqueue(pk, self._peer, self.link.latency_ms / 1000)

    def _receive(self, latency: float) -> None:
        while True:
            try:
                raw, address = self._sock.recvfrom(64)
            except OSError:  # nothing more to read (BlockingIOError), or the socket is gone
                return
            if not raw or self.disconnected:
                continue
            try:
                self._datagram(raw, address, latency)
            except Exception as e:  # noqa: BLE001 - one datagram's failure, kept to it
                self.health.dropped("a datagram the mock failed on", e)

    def _datagram(self, raw: bytes, address, latency: float) -> None:
        if raw == SCAN_PROBE:  # cflib's UDP scan: the endpoint answers, the Crazyflie never sees it
            if address == self._peer:
                self._peer_heard = self.clock()
            self._enqueue(Packet.from_bytes(raw), address, 2 * latency)
            return
        pk = self._packet(raw)
        if pk is None or not self._owns_link(address, pk.port, latency):
            return
        # latency on the way in: the request is seen later; the reply inherits it
        with self.lock:
            replies = self._handle(pk)
        for reply in replies:
            if reply.port == Port.MEM and reply.channel == Mem.READ and reply.data \
                    and reply.data[0] == self._usd_memory_id:  # the log's reads only
                self._reads += 1
                if self.link.read_loss and self._rng.random() < self.link.read_loss:
                    continue
            self._enqueue(reply, address, 2 * latency)

    def _packet(self, raw: bytes) -> Packet | None:
        """The CRTP packet a link brought, or None: bytes that are none (nothing, or a payload
        over 30 bytes, more than the firmware's packets hold: crtp.h's CRTP_MAX_DATA_SIZE) are
        dropped, never answered (an echo of them would be no CRTP packet either)."""
        try:
            return Packet.from_bytes(raw)
        except FormatError as e:
            self.health.dropped("bytes that are no CRTP packet", e)
            return None

    def _owns_link(self, address, port: int, latency: float) -> bool:
        """Whether a packet from ``address`` reaches the Crazyflie: the owner's do, and a
        newcomer's unless the owner holds the link; a newcomer refused is told on its console.

        A client holds the link once it has used the Crazyflie (anything but link control:
        cflib's power switch only sends bootloader commands, and leaves its socket open),
        for as long as its socket is open and it is heard (a connected cflib pings ten times
        a second)."""
        now = self.clock()
        if address == self._peer:
            self._peer_heard = now
            self._peer_holds |= port != Port.LINKCTRL
            return True
        if self._peer is not None and self._peer_holds and not self._owner_gone(now):
            if self._busy.take(now):  # one budget for all: spoofed sources get no more of it
                for line in link_service.console_lines(LINK_TAKEN + "\n"):
                    self._enqueue(line, address, 2 * latency)
            return False
        self._peer, self._peer_heard, self._peer_holds = address, now, port != Port.LINKCTRL
        return True

    def _owner_gone(self, now: float) -> bool:
        host, port = self._peer[:2]
        if now - self._peer_heard > OWNER_IDLE_S:
            return True
        if not ipaddress.ip_address(host).is_loopback:
            return False
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((host, port))  # free again: the owner's socket is closed
            return True
        except OSError:
            return False
        finally:
            probe.close()

    def _receive_air(self) -> None:
        while True:
            try:
                raw, address = self._air_sock.recvfrom(128)
            except OSError:  # nothing more to read (BlockingIOError), or the socket is gone
                return
            try:
                self._attempt(raw, address)
            except Exception as e:  # noqa: BLE001 - one radio packet's failure, kept to it
                self.health.dropped("a radio packet the mock failed on", e)

    def _attempt(self, raw: bytes, address) -> None:
        """One transmission in the air: heard and acknowledged if it is for this Crazyflie."""
        try:
            seq, radio, payload, no_ack = air.decode_attempt(raw)
        except Exception:  # noqa: BLE001 - noise in the air: nothing heard
            return
        if radio != self.radio or self.cf.power == OFF or not payload:
            return  # another channel or address, no payload, or the radio chip is off: nothing heard
        self._heard_at = self.clock()
        ack = self.chip.hear(payload, broadcast=no_ack)  # only the radio thread touches the chip
        if ack is not None:
            try:
                self._air_sock.sendto(air.REPLY.pack(seq) + ack, address)
            except OSError:
                pass
        if self.lock.acquire(blocking=False):  # the STM32 is idle between two slices: now
            try:
                self._handle_radio_packets()
            finally:
                self.lock.release()

    def _handle(self, pk: Packet) -> list:
        """The Crazyflie's answer to one packet. A packet the simulation fails on is dropped,
        counted and told once a kind (a bug of the mock's, worth a report): a Crazyflie never
        stops answering because of what one packet held."""
        try:
            return self.cf.handle(pk)
        except Exception as e:  # noqa: BLE001 - any failure of one packet, kept to that packet
            self.health.dropped(f"a packet on port {pk.port} channel {pk.channel} the simulation "
                                "failed on", e)
            return []

    def _handle_radio_packets(self) -> None:
        while self._stm_rxq:
            pk = self._packet(self._stm_rxq.popleft())
            if pk is not None:
                self._from_radio(pk)

    def _from_radio(self, pk: Packet) -> None:
        """A packet the radio chip passed on: to the STM32, or the chip's own command."""
        command = link_service.radio_command(pk)
        replies = self._handle(pk)
        if command is not None:  # handled by the chip: only some commands answer, and at once
            if command[0] == link_service.NRF51 and command[1] not in NRF_ANSWERS:
                return
            self.chip.txq.extend(bytearray(r.to_bytes()) for r in replies)
            return
        self._stm_txq.extend(replies)

    def _from_serial(self, raw: bytes) -> None:
        pk = self._packet(raw)
        for reply in self._handle(pk) if pk is not None else ():
            self.uart.send(reply)

    def _next_downlink(self) -> Packet | None:
        return self._stm_txq.popleft() if self._stm_txq else None

    def _enqueue(self, pk: Packet, address, delay: float) -> None:
        heapq.heappush(self._queue, (self.clock() + delay, next(self._seq), pk.to_bytes(), address))

    def send_due(self) -> None:
        """What the link may send now of the queued replies and log data."""
        now = self.clock()
        while self._queue and self._queue[0][0] <= now:
            if self._budget is not None and not self._budget.take(now):
                return  # the link's budget is spent: the rest waits its turn
            _, _, raw, address = heapq.heappop(self._queue)
            if self.disconnected:
                continue
            try:
                self._sock.sendto(raw, address)
            except OSError:
                pass


def catch_up(servers: list[MockServer], between: Callable[..., None] = lambda timeout=0.0: None,
             room=None) -> None:
    """Simulated time up to now, or :data:`ROUND_S` on, every Crazyflie a slice at a time in
    turn, ``between()`` (a look at the sockets) after each slice: a request never waits for
    more than a round of slices, and the Crazyflies of a swarm stay within a slice of each
    other however far the machine lets the simulation fall behind (one catching up alone
    would fly ahead). Behind real time, the rounds stay short, so what the Crazyflie sends
    leaves as it is made rather than in a burst its client would drop. Then how far behind
    real time each is left (:meth:`MockServer.check_pace`).

    A swarm's ``room`` (:class:`~.swarm.Room`) has its members meet at its sync points: none
    passes one before every member, in this process or another, has reached it and told the
    room where its body is; ``between(timeout)`` answers the sockets while it waits."""
    if room is None:
        _advance_together([(s, min(s.sim_time(), s.cf.t + ROUND_S)) for s in servers], between)
    else:
        room.begin(servers, between)
        target = min(min(s.sim_time(), s.cf.t + ROUND_S) for s in servers)
        while True:
            sync_at = room.next_sync()
            _advance_together([(s, min(target, sync_at)) for s in servers], between)
            if target < sync_at or not room.sync(servers, between):
                break
    for server in servers:
        server.check_pace()
    if room is not None:
        room.report(servers)


def _advance_together(due: list, between) -> None:
    """Each server to its target, a slice at a time in turn, ``between()`` after each slice."""
    while due:
        still = []
        for server, target in due:
            if not server.advance_slice(target):
                still.append((server, target))
            between()
        due = still


def serve(servers: list[MockServer], stop: threading.Event, room=None) -> None:
    """One thread for several simulated Crazyflies: requests answered as they come, each
    Crazyflie's time moved on in turn and in slices, and the sockets looked at between slices,
    so a radio chip answers within a round trip however many Crazyflies share the thread
    (threads of their own would wait for each other's turn at the interpreter). The servers
    hold their own failures; one that escapes them costs a round, never the thread. A swarm's
    ``room`` keeps its members, here and in other processes, on one clock (:func:`catch_up`)."""
    sel = selectors.DefaultSelector()
    owner = {}

    def listen() -> None:  # a serial port is listened to only while a client holds it
        wanted = {sock: server for server in servers for sock in server.sockets()}
        if room is not None:
            wanted.update({sock: room for sock in room.sockets()})
        for sock in set(owner) - set(wanted):
            sel.unregister(sock)
            del owner[sock]
        for sock in set(wanted) - set(owner):
            sel.register(sock, selectors.EVENT_READ)
            owner[sock] = wanted[sock]

    def answer(timeout: float = 0.0) -> None:
        for key, _ in sel.select(timeout):
            if key.fileobj in owner:
                owner[key.fileobj].readable(key.fileobj)
        for server in servers:  # the replies at once, not after the round: a simulation
            server.send_due()  # that has fallen behind real time still answers within a slice

    try:
        while not stop.is_set():
            try:
                listen()
                answer(min(server.wake_in() for server in servers))
                catch_up(servers, answer, room)
                for server in servers:
                    server.flush()
            except Exception as e:  # noqa: BLE001 - the loop outlives any failure
                servers[0].health.failed("mock's service loop", e, servers[0].cf.t)
                stop.wait(IDLE_WAKE_S)  # a failure that repeats costs no busy loop
    finally:
        sel.close()


def air_loop(servers: list[MockServer], stop: threading.Event) -> None:
    """The radio chips' thread: every packet heard is acknowledged at once, whatever the
    simulation is busy with (a radio round trip is shorter than one of its slices can be)."""
    sel = selectors.DefaultSelector()
    for server in servers:
        sel.register(server._air_sock, selectors.EVENT_READ, server)
    try:
        while not stop.is_set():
            try:
                for key, _ in sel.select(0.05):
                    key.data._receive_air()
            except Exception as e:  # noqa: BLE001 - the radio outlives any failure
                servers[0].health.failed("mock's radio loop", e, servers[0].cf.t)
                stop.wait(IDLE_WAKE_S)
    finally:
        sel.close()


def start_threads(servers: list[MockServer], stop: threading.Event, name: str,
                  room=None) -> list:
    threads = [threading.Thread(target=serve, args=(servers, stop, room), name=name, daemon=True)]
    radios = [s for s in servers if s._air_sock is not None]
    if radios:
        threads.append(threading.Thread(target=air_loop, args=(radios, stop), name=f"{name}-radio",
                                        daemon=True))
    for thread in threads:
        thread.start()
    return threads


class MockGroup:
    """Several :class:`MockServer` served by one thread (a swarm in one room, or many mocks);
    a ``room`` (:class:`~.swarm.Room`) keeps them on one clock with a swarm's other members."""

    def __init__(self, servers: list[MockServer], room=None):
        self.servers = list(servers)
        self.room = room
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def open(self, t0: float | None = None) -> None:
        """Bind every server's sockets, on one simulated clock (started at ``t0``, by default now)."""
        for server in self.servers:
            server.open()
        t0 = self.servers[0].clock() if t0 is None else t0
        for server in self.servers:  # one simulated clock for all
            server._t0 = t0

    def __enter__(self) -> "MockGroup":
        self._start()
        return self

    def _start(self) -> None:
        self.open()
        self._threads = start_threads(self.servers, self._stop, "lhlink-mock-group", self.room)

    @property
    def behind_count(self) -> int:
        """Episodes of the group falling behind real time (as the servers' health tells them:
        a group sharing one :class:`~.health.Health` counts each episode once)."""
        return max((server.behind_count for server in self.servers), default=0)

    def close(self) -> None:
        for server in self.servers:
            server.close()
            if server._tmp:
                server._tmp.cleanup()

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._finish()

    def _finish(self) -> None:
        if self.room is not None:
            self.room.stopping.set()
        for thread in self._threads:
            thread.join(timeout=5)
        self.close()
