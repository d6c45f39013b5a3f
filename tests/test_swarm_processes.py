"""A swarm spread over processes: one room, one clock, the same recordings however it is split.

The swarm runs on a clock the test moves by hand (:class:`~lhlink.mock.swarm.SharedClock`), so
each member handles each request at a known simulated time; the requests are the raw packets a
client sends (parameter writes for the card and the LEDs, high-level commands), each answered
before the test goes on. Two members hover, one in the line between a station and the
other's deck, which it shadows."""
from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from lhlink.mock.health import Health
from lhlink.mock.swarm import SEEN_AFTER, SLOTS, SYNC_S, Room, SharedClock, Swarm
from lhlink.mock.variables import Registry
from lhlink.protocol import usdlog
from lhlink.protocol.crtp import HighLevel, Packet, Param, Port
from support import dataset_scene

PARAMS = Registry.firmware("param")
STEP_S = 0.01  # the test's clock moves on this much at a time
CAUGHT_UP_S = 120.0
HOVER_M = 0.5  # how long a loaded machine may take for one step of two members


class Client:
    """A raw UDP client of one member: requests sent one at a time, each answered first."""

    def __init__(self, uri: str):
        host, port = uri.removeprefix("udp://").split(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(CAUGHT_UP_S)
        self.sock.connect((host, int(port)))

    def request(self, pk: Packet, answer_port: int) -> None:
        """Sent while the member's clock stands still (at a time it has caught up with)."""
        self.sock.send(pk.to_bytes())
        while Packet.from_bytes(self.sock.recv(64)).port != answer_port:
            pass  # the boot's console lines come first

    def set_param(self, name: str, value) -> None:
        var = PARAMS.by_name(name)
        data = struct.pack("<H", PARAMS.index_of(name)) + var.pack(value)
        self.request(Packet(Port.PARAM, Param.WRITE, data), Port.PARAM)

    def high_level(self, fmt: str, *values) -> None:
        self.sock.send(Packet(Port.SETPOINT_HL, 0, struct.pack(fmt, *values)).to_bytes())
        read = struct.pack("<H", PARAMS.index_of("usd.logging"))  # answered after the command
        self.request(Packet(Port.PARAM, Param.READ, read), Port.PARAM)

    def close(self) -> None:
        self.sock.close()


def _run_to(swarm: Swarm, clock: SharedClock, t_s: float) -> None:
    """The clock on to ``t_s`` a step at a time, every member caught up with each step."""
    k = round(clock.t / STEP_S)
    while clock.t < t_s - 1e-9:
        k += 1
        clock.t = k * STEP_S
        _caught_up(swarm, clock.t)


def _caught_up(swarm: Swarm, t_s: float) -> None:
    deadline = time.monotonic() + CAUGHT_UP_S
    while min(swarm.sim_times()) < t_s:
        assert swarm.alive() and time.monotonic() < deadline, swarm.sim_times()
        time.sleep(0.002)


def _record(tmp_path, processes: int) -> dict:
    scene = dataset_scene()  # the 2021 build: its lhAngle events show the shadowing
    clock = SharedClock()
    with Swarm(2, scene=scene, card=tmp_path / f"in{processes}", port=0, processes=processes,
               clock=clock) as swarm:
        clients = [Client(m.uri) for m in swarm.members]
        _run_to(swarm, clock, STEP_S)  # every request after the events due when it comes
        for c in clients:
            c.set_param("activeMarker.mode", 0)
            c.set_param("usd.logging", 1)
        _run_to(swarm, clock, 0.5)
        # cf1 hovers at 0.5 m; cf0 in the line from station 0 to cf1's deck, a fifth of the way
        # up from cf1 (both fly the same few cm high: the line still runs through cf0's body)
        origin = np.asarray(scene.system.geometries[0].origin, float)
        start = np.asarray(scene.motion_spec.get("start", [0, 0, 0]), float)
        hover = start + swarm.offsets[1] + [0, 0, HOVER_M]
        goal = origin + 0.8 * (hover - origin)
        for c, height in zip(clients, (goal[2], HOVER_M)):
            c.high_level("<BBff?f", HighLevel.TAKEOFF_2, 0, float(height), 0.0, False, 1.5)
        _run_to(swarm, clock, 2.0)
        clients[0].high_level("<BBBBfffff", HighLevel.GO_TO_2, 0, 0, 0, *map(float, goal), 0.0, 2.0)
        _run_to(swarm, clock, 4.5)
        for c in clients:
            c.set_param("activeMarker.mode", 1)
        _run_to(swarm, clock, 5.5)
        for c in clients:
            c.set_param("activeMarker.mode", 0)
            c.set_param("usd.logging", 0)
            c.close()
        cards = [m.card for m in swarm.members]
    return {f"{card.name}/{name}": (card / name).read_bytes()
            for card in cards for name in ("log00", "mocap00.npy")}


def test_a_swarm_split_over_two_processes_records_what_one_process_records(tmp_path):
    one, two = _record(tmp_path, 1), _record(tmp_path, 2)
    assert sorted(one) == sorted(two) == ["cf0/log00", "cf0/mocap00.npy", "cf1/log00",
                                          "cf1/mocap00.npy"]
    for name in one:
        assert one[name] == two[name], f"{name} differs between one process and two"
    # cf0 shadows station 0 from cf1's deck: no angles from it while cf0 is in the way, those
    # from station 1 as ever
    angles = usdlog.loads(one["cf1/log00"])["lhAngle"]
    t, station = np.asarray(angles["timestamp"], float), np.asarray(angles["basestation"])
    late = t > t.max() - 1000  # ms: the last second of the recording
    assert (late & (station == 0)).sum() < 0.1 * (late & (station == 1)).sum()


def test_the_room_tells_a_deck_where_the_others_were_two_sync_points_before():
    room = Room(3)
    room.synced = 4  # past sync point 4: the bodies of point 2, moved on at their velocity
    room.bodies[2 % SLOTS] = [[0, 0, 1, 1, 0, 0], [2, 0, 1, 0, 0, 0], [0, 3, 1, 0, 0, -1]]
    others = room.others(1, 4 * SYNC_S + 0.005)
    assert SEEN_AFTER == 2 and np.allclose(others, [[0.025, 0, 1], [0, 3, 0.975]])
    with pytest.raises(ValueError, match="1 to 2 processes"):
        Swarm(2, processes=3)


@pytest.mark.parametrize("processes", [1, 2])
def test_a_swarm_behind_real_time_counts_each_episode_once(tmp_path, processes):
    """The clock jumps a second ahead, twice: each time the members are behind until they have
    caught up (one episode for the swarm, however many members and processes), and say so
    (one line in one process; a line per process, naming its members, in several)."""
    clock, lines = SharedClock(), []
    options = {"health": Health(lines.append)} if processes == 1 else {}
    with Swarm(3, card=tmp_path / "cards", port=0, processes=processes, clock=clock,
               **options) as swarm:
        _run_to(swarm, clock, STEP_S)
        assert swarm.behind_count == 0
        for episode in (1, 2):
            clock.t = round(clock.t + 1.0, 6)
            _caught_up(swarm, clock.t)
            assert swarm.behind_count == episode
        assert lines == [] if processes > 1 else len(lines) == 2 and "behind real time" in lines[0]
