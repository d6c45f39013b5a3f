"""The mock's hand (issue 26): the body placed, carried, tilted and put down on the simulated
clock, seen by the deck; the same over the control channel while cflib holds the link, and
from lhlink's client; bad lines refused in one line, the mock never stopped."""
from __future__ import annotations

import socket
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from support import mock_server, step
from lhlink.device.hand import HandClient, hand_near
from lhlink.device.link import DeviceError
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.flight.body import euler
from lhlink.mock.hand import Hand, HandError
from lhlink.mock.server import MockServer
from lhlink.mock.motion import Sweep
from lhlink.mock.scene import load
from lhlink.protocol import hand as protocol
from lhlink.protocol.hand import Command, HandCommandError


@pytest.fixture
def cf(tmp_path):
    """The packaged scene's Crazyflie (a flown body on the floor), stepped by the test."""
    return SimCrazyflie(load(), tmp_path / "card")


def test_a_placed_body_is_held_there_turned_and_tilted_whatever_its_motors_do(cf):
    hand = Hand(cf)
    hand.place((0.5, -0.3, 1.2), 30.0, 10.0, -5.0)
    step(cf, 0.5)
    where = hand.where()
    assert where.state == "held"
    assert np.allclose(where.position, (0.5, -0.3, 1.2))
    assert np.allclose([where.yaw_deg, where.roll_deg, where.pitch_deg], [30, 10, -5])
    assert np.allclose(cf.body.position(cf.t), (0.5, -0.3, 1.2))  # what the deck and mocap see
    roll, pitch, yaw = np.degrees(euler(cf.body.state.q))
    assert np.allclose([roll, pitch, yaw], [10, -5, 30])


def test_a_carried_body_goes_through_the_path_at_the_speed_and_stays_at_its_end(cf):
    hand = Hand(cf)
    hand.place((0.0, 0.0, 1.0))
    seconds = hand.carry([(1.0, 0.0, 1.0), (1.0, 1.0, 1.0)], 0.5)
    assert seconds == pytest.approx(4.0)
    start = cf.t
    step(cf, 1.0)
    assert hand.where().state == "carried"
    assert np.allclose(cf.body.position(cf.t), (0.5 * (cf.t - start), 0, 1), atol=1e-3)
    assert np.allclose(cf.body.state.velocity, (0.5, 0, 0))
    step(cf, 2.0)
    assert np.allclose(cf.body.position(cf.t), (1.0, 0.5 * (cf.t - start - 2.0), 1), atol=1e-3)
    step(cf, 1.5)
    where = hand.where()
    assert where.state == "held" and np.allclose(where.position, (1, 1, 1))


def test_put_down_sets_it_on_the_floor_level_and_lets_physics_have_it(cf):
    hand = Hand(cf)
    hand.place((0.2, 0.4, 0.9), 45.0, 20.0, 0.0)
    hand.put_down()
    step(cf, 0.5)
    where = hand.where()
    assert where.state == "down" and np.allclose(where.position, (0.2, 0.4, 0.0))
    assert abs(where.roll_deg) < 1e-6 and where.yaw_deg == pytest.approx(45.0)
    assert cf.body.held is None and cf.body.at_rest  # on its legs, rotors stopped


def test_tilt_keeps_place_and_yaw(cf):
    hand = Hand(cf)
    hand.place((0.0, 0.5, 1.0), -60.0)
    hand.tilt(15.0, 25.0)
    where = hand.where()
    assert np.allclose(where.position, (0, 0.5, 1))
    assert np.allclose([where.yaw_deg, where.roll_deg, where.pitch_deg], [-60, 15, 25])


def test_a_scripted_body_takes_the_hand_too(tmp_path):
    scene = load()
    scene = replace(scene, motion=Sweep([0, 0, 1], [0.5, 0.5, 0.2]), motion_spec={"kind": "sweep"})
    cf = SimCrazyflie(scene, tmp_path / "card")
    hand = Hand(cf)
    hand.place((1.0, 1.0, 0.5), 90.0)
    step(cf, 0.2)
    assert np.allclose(cf.body.position(cf.t), (1, 1, 0.5)) and cf.body.still
    hand.put_down()
    assert np.allclose(cf.body.position(cf.t), (1, 1, 0)) and hand.where().yaw_deg == pytest.approx(90)


@pytest.mark.parametrize("call, message", [
    (lambda h: h.place((0, 0)), "three numbers"),
    (lambda h: h.place((0, 0, float("nan"))), "not a finite number"),
    (lambda h: h.place((0, 0, 2000)), "within 1000 m"),
    (lambda h: h.place((0, 0, 0), "north"), "not a number"),
    (lambda h: h.carry([(0, 0, 1)], 0.0), "speed 0 m/s"),
    (lambda h: h.carry([(0, 0)], 1.0), "a path is 1 to 200 points"),
    (lambda h: h.carry(np.zeros((201, 3)), 1.0), "a path is 1 to 200 points"),
])
def test_what_no_hand_can_do_is_refused_naming_it(cf, call, message):
    hand = Hand(cf)
    before = cf.body.position(cf.t)
    with pytest.raises(HandError, match=message):
        call(hand)
    assert np.allclose(cf.body.position(cf.t), before) and hand.where().state == "free"


# --- the line protocol ------------------------------------------------------------------------

@given(st.lists(st.floats(-999, 999, allow_nan=False), min_size=3, max_size=3),
       st.floats(-720, 720))
def test_a_command_reads_back_from_its_line(position, yaw):
    command = Command("place", (*position, yaw))
    assert protocol.parse(command.line()) == Command("place", tuple(float(v) for v in (*position, yaw)))


@pytest.mark.parametrize("line, message", [
    ("", "an empty line"),
    ("fly 1 2 3", "fly: no such command"),
    ("place 1 2", "place: 3 or 4 or 6 numbers, not 2"),
    ("place 1 2 3 4 5", "not 5"),
    ("place a b c", "a is not a number"),
    ("place 1 2 inf", "inf is not a finite number"),
    ("place 1 2 1e9", "within 1000 m"),
    ("carry 1 1 2", "SPEED then one or more points"),
    ("carry 11 0 0 1", "speed 11 m/s"),
    ("carry 1 " + "0 0 1 " * 201, "201 points; at most 200"),
    ("wait -1", "wait: -1 s: 0 to 600"),
    ("where 1", "where: 0 numbers, not 1"),
])
def test_a_bad_line_is_refused_naming_what(line, message):
    with pytest.raises(HandCommandError, match=message):
        protocol.parse(line)


def test_a_where_answer_reads_back():
    where = protocol.Where(1.5, (0.1, -0.2, 0.3), 10.0, -0.0, 2.0, "held")
    assert protocol.parse_where(where.line()) == where
    with pytest.raises(HandCommandError, match="not an answer to where"):
        protocol.parse_where("ok t=1 x=2")


# --- the control channel, while cflib holds the link ------------------------------------------

@pytest.fixture
def served(tmp_path):
    with mock_server(tmp_path, control=0) as mock:
        yield mock


def test_the_channel_moves_the_body_while_a_client_holds_the_link(served, tmp_path):
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    with SyncCrazyflie(served.uri, cf=Crazyflie(rw_cache=str(tmp_path / "cache"))), \
            HandClient("127.0.0.1", served.control.port) as hand:
        hand.place((0.4, 0.1, 1.1), 15.0)
        t = hand.wait(0.2)
        where = hand.where()
        assert where.t >= t and where.state == "held"
        assert np.allclose(where.position, (0.4, 0.1, 1.1)) and where.yaw_deg == pytest.approx(15)
        seconds = hand.carry([(0.4, 0.6, 1.1)], 1.0)
        assert seconds == pytest.approx(0.5)
        hand.wait(seconds + 0.05)
        assert np.allclose(hand.where().position, (0.4, 0.6, 1.1))
        hand.tilt(5.0, 0.0)
        hand.put_down()
        assert hand.where().state == "down" and hand.where().position[2] == 0.0
        with pytest.raises(DeviceError, match="place: 3 or 4 or 6 numbers"):
            hand.ask(Command("place", (1.0,)))
        assert served.where().state == "down"  # the same hand from Python


def test_a_bad_line_gets_one_line_and_the_channel_and_mock_go_on(served):
    with socket.create_connection(("127.0.0.1", served.control.port), timeout=10) as sock:
        lines = sock.makefile("rb")
        assert lines.readline().strip().decode() == protocol.GREETING
        for bad in (b"\xff\xfe\n", b"place 1 2\n", b"\n", b"carry nan 0 0 0\n"):
            sock.sendall(bad)
            assert lines.readline().startswith(b"error: ")
        sock.sendall(b"where\n")
        assert lines.readline().startswith(b"ok t=")
        sock.sendall(b"x" * protocol.MAX_LINE)  # a line without end: refused and let go
        assert lines.readline().startswith(b"error: a line of more than")
        assert lines.readline() == b""
    assert all(t.is_alive() for t in served._threads) and served.control._thread.is_alive()
    with HandClient("127.0.0.1", served.control.port) as hand:
        assert hand.where().state == "free"


def test_a_loopback_mock_with_its_hand_on_its_port_number_is_found(tmp_path):
    with mock_server(tmp_path, name="a") as plain:
        assert hand_near(plain.uri) is None  # no hand served
    with socket.socket() as probe:  # a port free for UDP and TCP alike
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with MockServer(port=port, card=tmp_path / "b", control=port) as mock:
        hand = hand_near(mock.uri)
        assert hand is not None
        hand.close()
    with socket.create_server(("127.0.0.1", 0)) as silent:  # another service, saying nothing
        assert hand_near(f"udp://127.0.0.1:{silent.getsockname()[1]}") is None
    assert hand_near("radio://0/80/2M/E7E7E7E7E7") is None
    assert hand_near("udp://192.0.2.1:19850") is None  # not this machine: not even tried


def test_a_port_taken_leaves_no_mock_running(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        mock = mock_server(tmp_path, control=taken.getsockname()[1])
        with pytest.raises(OSError):
            mock.start()
        assert mock._threads == [] and mock._sock is None


def test_a_wait_the_clock_never_reaches_is_answered_with_an_error(tmp_path, monkeypatch):
    from lhlink.mock import hand as hand_module
    monkeypatch.setattr(hand_module, "WAIT_WALL_LIMIT_S", 0.0)
    with mock_server(tmp_path, control=0, speed=0.0) as mock, \
            HandClient("127.0.0.1", mock.control.port) as hand:
        with pytest.raises(DeviceError, match="did not get there"):
            hand.wait(1.0)
        with pytest.raises(HandError, match="did not go 1 s on"):
            mock.wait(1.0, timeout_s=0.0)

