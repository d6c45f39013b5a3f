"""A swarm in one room: several simulated Crazyflies under the same base stations.

The Crazyflies start in a row along the room's x axis, a spacing apart and
centred on the scene's start (so a session flying the same pattern on every
one, each shifted by its own offset, never brings two together). The k-th
listens at the k-th
next radio address on the channel and at the k-th next UDP port, logs to a
card of its own (``CARD/cfK``) and draws its own noise (seed ``seed + k``).
All share one simulated clock and one motion-capture system (its frame and
clock; a recording per body, as a multi-body export gives), and each
Lighthouse deck is shadowed by the other bodies: a sensor whose ray to a
station passes within a body's radius of another Crazyflie misses that
station's sweeps.

The members may be served by one thread (:class:`~.server.MockGroup`) or
spread over several processes, so that a swarm uses the machine's cores. Either
way they tell a :class:`Room` where their bodies are every :data:`SYNC_S` of
simulated time, and a deck sees the others where they were :data:`SEEN_AFTER`
sync points before (moved on at their velocity then): no member runs further
ahead of the slowest than that. So what each member records depends on the
seed and on what its clients did when, never on how the swarm was split.
"""
from __future__ import annotations

import multiprocessing
import signal
import socket
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lhlink.protocol.swarm import row

from ..radio import air
from .health import Health, to_stderr
from .scene import DEFAULT_SCENE, Scene, load
from .server import BASE_PORT, MockGroup, MockServer, start_threads

SPACING_M = 0.5
SYNC_S = 0.01
"""Simulated seconds between two sync points of a swarm's members."""
SEEN_AFTER = 2
"""Sync points a body's place takes to reach the others: between sync points k and k + 1 a deck
sees the other bodies where they were at k - SEEN_AFTER (moved on at their velocity then), so a
process may run that many sync points ahead of the slowest before it waits (a busy machine's
scheduling hiccups absorbed, not passed on to every member)."""
SLOTS = 2 * SEEN_AFTER + 2  # sync points the room keeps: none is overwritten while still read
WAIT_S = 0.005  # a member waiting at a sync point looks at its sockets this often (a peer
# process that gets there rings its doorbell, which ends the wait at once)
START_TIMEOUT_S = 120.0  # a member process's start (a fresh interpreter importing lhlink)
STOP_TIMEOUT_S = 30.0
BODY = 6  # a body as the room holds it: position, then velocity


@dataclass(frozen=True)
class Member:
    """One Crazyflie of a swarm, as a client reaches it."""

    name: str
    uri: str
    radio_uri: str | None
    card: Path


class Room:
    """Where a swarm's members meet: at each sync point every member's body (position and
    velocity), and which sync point each process's members have reached.

    ``buffers`` holds them in shared memory (:meth:`shared`) for members in several
    processes; this process serves ``members`` (their indices in the swarm) as process
    ``worker`` of ``workers``. Without buffers, one process serves them all."""

    def __init__(self, n: int, buffers=None, worker: int = 0, members=None, workers: int = 1):
        self.n, self.worker, self.workers = n, worker, workers
        self.members = list(range(n)) if members is None else list(members)
        buffers = buffers or self.buffers(n, workers, shared=False)
        self._buffers = buffers
        self.reached = np.frombuffer(buffers[0], np.int64)  # per process: its last sync point
        self.bodies = np.frombuffer(buffers[1], np.float64).reshape(SLOTS, n, BODY)
        self.times = np.frombuffer(buffers[2], np.float64)  # each member's simulated time
        self.behind = np.frombuffer(buffers[3], np.int64)  # per process: episodes behind
        self.synced: int | None = None  # the last sync point this process's members passed
        self.stopping = threading.Event()
        self.peers: list[int] = []  # the other processes' doorbell ports
        self._doorbell = None
        if workers > 1 and self.members:
            self._doorbell = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._doorbell.bind(("127.0.0.1", 0))
            self._doorbell.setblocking(False)

    @staticmethod
    def buffers(n: int, workers: int, shared: bool = True) -> tuple:
        """The room's memory: shared between processes (``multiprocessing`` raw arrays, handed to
        them as they start), or of this process only."""
        sizes = (("q", workers), ("d", SLOTS * n * BODY), ("d", n), ("q", workers))
        if shared:
            ctx = multiprocessing.get_context("spawn")
            made = tuple(ctx.RawArray(kind, size) for kind, size in sizes)
        else:
            made = tuple(bytearray(8 * size) for _, size in sizes)
        np.frombuffer(made[0], np.int64)[:] = -1
        return made

    @property
    def doorbell_port(self) -> int | None:
        return self._doorbell.getsockname()[1] if self._doorbell else None

    def attach(self, servers: list[MockServer]) -> None:
        """Each served Crazyflie's deck shadowed by the room's other bodies."""
        for k, server in zip(self.members, servers):
            cf = server.cf
            cf.lighthouse.others = lambda k=k, cf=cf: self.others(k, cf.t)

    def others(self, k: int, t_s: float) -> list[np.ndarray]:
        """Where the bodies other than member ``k``'s are at ``t_s``: as they were at the sync
        point :data:`SEEN_AFTER` before the last, moved on at their velocity then."""
        if self.synced is None or self.n == 1:
            return []
        seen = self._seen(self.synced)
        bodies = self.bodies[seen % SLOTS]
        now = bodies[:, :3] + bodies[:, 3:] * (t_s - seen * SYNC_S)
        return [now[j] for j in range(self.n) if j != k]

    @staticmethod
    def _seen(point: int) -> int:
        """The sync point whose bodies a deck sees after ``point``."""
        return max(0, point - SEEN_AFTER)

    def next_sync(self) -> float:
        return (self.synced + 1) * SYNC_S

    def begin(self, servers: list[MockServer], between) -> None:
        """The first sync point, at simulated time 0, before anything moves."""
        if self.synced is None:
            self._meet(servers, 0, between)

    def sync(self, servers: list[MockServer], between) -> bool:
        """This process's members at the next sync point: tell the room where they are, and wait
        until every member has told the bodies its decks see next (``between(timeout)`` answers
        the sockets meanwhile); False if the swarm is stopping instead."""
        return self._meet(servers, self.synced + 1, between)

    def _meet(self, servers: list[MockServer], point: int, between) -> bool:
        slot = self.bodies[point % SLOTS]
        for k, server in zip(self.members, servers):
            body = server.cf.body
            slot[k, :3] = body.position(server.cf.t)
            slot[k, 3:] = body.state.velocity
        self.reached[self.worker] = point
        for port in self.peers:
            try:
                self._doorbell.sendto(b"\0", ("127.0.0.1", port))
            except OSError:
                pass
        while self.reached.min() < self._seen(point):
            if self.stopping.is_set():
                return False
            between(WAIT_S)
        self.synced = point
        return True

    def sockets(self) -> list:
        return [self._doorbell] if self._doorbell is not None else []

    def readable(self, sock) -> None:
        while True:
            try:
                sock.recv(16)
            except OSError:  # rung as often as it was: drained
                return

    def report(self, servers: list[MockServer]) -> None:
        """Each member's simulated time and this process's episodes behind real time, for whoever
        watches the swarm."""
        for k, server in zip(self.members, servers):
            self.times[k] = server.cf.t
        self.behind[self.worker] = max(server.behind_count for server in servers)

    def close(self) -> None:
        if self._doorbell is not None:
            self._doorbell.close()


class SharedClock:
    """A wall clock moved by hand (``clock.t = ...``) that every process of a swarm reads: a
    test's or a benchmark's, as ``MockServer(clock=...)`` takes one."""

    def __init__(self, t: float = 0.0):
        self._value = multiprocessing.get_context("spawn").RawValue("d", t)

    @property
    def t(self) -> float:
        return self._value.value

    @t.setter
    def t(self, value: float) -> None:
        self._value.value = value

    def __call__(self) -> float:
        return self._value.value


class Swarm(MockGroup):
    """``n`` mock Crazyflies in one room; a context manager, as a group. With ``processes``
    above 1 its members are spread over that many processes (consecutive members together),
    each serving its own in one thread; ``servers`` then is empty (the Crazyflies live in
    those processes) and ``members`` says where each is reached."""

    def __init__(self, n: int, scene: Scene | None = None, card: Path | str | None = None,
                 port: int = BASE_PORT, radio: air.RadioAddress | None = None,
                 spacing_m: float = SPACING_M, processes: int = 1, **server_options):
        if n < 1:
            raise ValueError(f"a swarm of {n}: at least one Crazyflie")
        if not 1 <= processes <= n:
            raise ValueError(f"a swarm of {n} in {processes} processes: 1 to {n} processes")
        scene = scene or load(DEFAULT_SCENE)
        self._tmp = tempfile.TemporaryDirectory(prefix="lhlink-swarm-") if card is None else None
        cards = Path(card if card is not None else self._tmp.name)
        self.offsets = [np.array(offset) for offset in row(n, spacing_m)]
        specs = [(k, scene.moved(offset, scene.seed + k), cards / f"cf{k}", port + k if port else 0,
                  radio.with_address_offset(k) if radio else None)
                 for k, offset in enumerate(self.offsets)]
        self.processes = processes
        self._workers: list = []
        if processes == 1:
            server_options.setdefault("health", Health())  # one line, one count for the swarm
            servers = [MockServer(s, c, p, radio=r, **server_options) for _, s, c, p, r in specs]
            super().__init__(servers, Room(n))
            self.room.attach(servers)
            return
        if "health" in server_options:
            raise ValueError("a swarm in several processes keeps a health of its own in each")
        super().__init__([])
        self._buffers = Room.buffers(n, processes)
        self.room = Room(n, self._buffers, members=[], workers=processes)  # the parent's view
        self._members: list[Member] = []
        self._clock = server_options.get("clock", time.monotonic)
        ctx = multiprocessing.get_context("spawn")
        chunks = np.array_split(np.arange(n), processes)
        for w, chunk in enumerate(chunks):
            mine = [specs[k] for k in chunk]
            parent, child = ctx.Pipe()
            process = ctx.Process(target=_serve_members, name=f"lhlink-swarm-{w}", daemon=True,
                                  args=(w, processes, n, mine, server_options, self._buffers,
                                        child))
            self._workers.append((process, parent))

    # the swarm as a whole
    @property
    def members(self) -> list[Member]:
        """Where each member is reached (its ports known once the swarm has started)."""
        if self.processes == 1:
            return [Member(f"cf{k}", s.uri, s.radio_uri, s.card) for k, s in enumerate(self.servers)]
        return list(self._members)

    @property
    def behind_count(self) -> int:
        """Episodes of the swarm falling behind real time (in several processes: the most any
        process counted; the members wait for each other, so all fall behind together)."""
        if self.processes == 1:
            return super().behind_count
        return int(self.room.behind.max())

    def sim_times(self) -> list[float]:
        """Each member's simulated time, as last reported (at the end of each catching up)."""
        if self.processes == 1:
            return [server.cf.t for server in self.servers]
        return self.room.times.tolist()

    def alive(self) -> bool:
        """Whether every thread or process serving the members still runs."""
        if self.processes == 1:
            return all(thread.is_alive() for thread in self._threads)
        return all(process.is_alive() for process, _ in self._workers)

    def _start(self) -> None:
        if self.processes == 1:
            super()._start()
            return
        try:
            self._start_workers()
        except BaseException:
            self._finish()
            raise

    def _start_workers(self) -> None:
        for process, _ in self._workers:
            process.start()
        doorbells, members = [], []
        for w, (process, pipe) in enumerate(self._workers):
            if not pipe.poll(START_TIMEOUT_S):
                raise RuntimeError(f"swarm process {w} did not start within {START_TIMEOUT_S:g} s")
            try:
                kind, *value = pipe.recv()
            except EOFError:
                raise RuntimeError(f"swarm process {w} stopped as it started (its traceback is "
                                   "above)") from None
            if kind == "failed":
                raise OSError(*value) if isinstance(value[0], int) else RuntimeError(value[0])
            ready_members, doorbell = value
            members += ready_members
            doorbells.append(doorbell)
        self._members = [Member(name, uri, radio_uri, Path(card))
                         for name, uri, radio_uri, card in members]
        t0 = self._clock()
        for w, (_, pipe) in enumerate(self._workers):
            pipe.send(("start", t0, [p for v, p in enumerate(doorbells) if v != w]))

    def _finish(self) -> None:
        if self.processes == 1:
            super()._finish()
        else:
            for process, pipe in self._workers:
                if process.is_alive():
                    try:
                        pipe.send(("stop",))
                    except OSError:
                        pass
            for process, pipe in self._workers:
                if process.pid is not None:
                    process.join(timeout=STOP_TIMEOUT_S)
                    if process.is_alive():
                        process.kill()
                        process.join(timeout=5)
                pipe.close()
        self.room.close()
        if self._tmp:
            self._tmp.cleanup()
            self._tmp = None


def _serve_members(worker: int, workers: int, n: int, specs: list, options: dict, buffers,
                   pipe) -> None:
    """A swarm process: its members' servers, on the parent's clock, in the shared room, until
    the parent says stop (or is gone)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the parent's, which stops us
    names = f"cf{specs[0][0]}" + (f"-cf{specs[-1][0]}" if len(specs) > 1 else "")
    health = Health(lambda line: to_stderr(line.replace("lhlink mock:", f"lhlink mock ({names}):", 1)))
    try:
        servers = [MockServer(s, c, p, radio=r, health=health, **options) for _, s, c, p, r in specs]
        room = Room(n, buffers, worker, [k for k, *_ in specs], workers)
        room.attach(servers)
        group = MockGroup(servers, room)
        group.open()
    except OSError as e:
        pipe.send(("failed", e.errno, e.strerror))
        return
    except Exception as e:  # noqa: BLE001 - told to the parent, which raises it
        pipe.send(("failed", f"{type(e).__name__}: {e}"))
        return
    pipe.send(("ready", [(f"cf{k}", s.uri, s.radio_uri, str(s.card)) for (k, *_), s in zip(specs, servers)],
               room.doorbell_port))
    try:
        message = pipe.recv()
        if message[0] == "start":
            _, t0, room.peers = message
            for server in servers:
                server._t0 = t0
            group._threads = start_threads(servers, group._stop, f"lhlink-swarm-{worker}", room)
            pipe.recv()  # "stop"
    except (EOFError, OSError):  # the parent is gone: stop as asked
        pass
    finally:
        group.__exit__(None, None, None)
        room.close()
