"""A Crazyflie nobody reads rests: its deck, estimator and flight stack skipped while it stands
unwatched, and on waking it is the Crazyflie it was (the estimate at the body, every station
received), in the four-station room on today's build and the dataset's."""
from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crazyflie.syncLogger import SyncLogger

from lhlink.mock.crazyflie import REST_AFTER_S, SimCrazyflie
from lhlink.mock.health import Health
from lhlink.mock.playback import attach_replay
from lhlink.mock.scene import SCENES, load
from lhlink.protocol.crtp import HighLevel, Packet, Port
from lhlink.protocol.firmware import BUILDS
from lhlink.radio.air import AirConditions, RadioAddress

from support import mock_server, smallest_log, step

FOUR = SCENES / "four-stations.yaml"
ALL_FOUR = 0b1111
RADIO = RadioAddress.parse("80/2M/E7E7E7E7E7")
STANDING_MM = 2.0  # the standing estimate's error in this room is a few tenths of a mm


def _received(cf: SimCrazyflie) -> int:
    return int(cf.logvars.by_name("lighthouse.bsReceive").get())


def _error_mm(cf: SimCrazyflie) -> float:
    return float(np.linalg.norm(cf.estimate - cf.pose(cf.t)) * 1000)


@pytest.mark.parametrize("build", BUILDS)
def test_an_unwatched_crazyflie_rests_and_wakes_as_it_was(tmp_path, build):
    cf = SimCrazyflie(load(FOUR), tmp_path / "card", build=build)
    cf.watched = False
    step(cf, REST_AFTER_S + 0.5, every=0.01)
    assert cf.resting and _received(cf) == ALL_FOUR and _error_mm(cf) < STANDING_MM
    frames, steps = cf.lighthouse._frame_seq, cf.stabilizer.steps
    step(cf, 5.0, every=0.01)
    assert cf.lighthouse._frame_seq == frames  # no sweep computed at rest
    assert cf.stabilizer.steps == steps + 2500  # its clocks went on: 500 steps a second
    cf.watched = True
    step(cf, 0.01, every=0.01)
    assert not cf.resting and _received(cf) == ALL_FOUR
    step(cf, 1.0, every=0.01)
    assert cf.lighthouse._frame_seq > frames and _received(cf) == ALL_FOUR
    assert _error_mm(cf) < STANDING_MM
    assert cf._ekf.P[0, 0] < 1e-5  # as settled as before (standing: about 1e-6)


def test_a_crazyflie_that_logs_flies_or_was_moved_does_not_rest(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "config.txt").write_bytes((SCENES / "config.txt").read_bytes())
    logging = SimCrazyflie(load(FOUR), tmp_path / "a")
    logging.usd.set_logging(1, logging.cf_us(0.0))
    flying = SimCrazyflie(load(FOUR), tmp_path / "b")
    flying.handle(Packet(Port.SETPOINT_HL, 0, struct.pack("<BBff?f", HighLevel.TAKEOFF_2, 0, 0.5,
                                                          0.0, False, REST_AFTER_S)))
    for cf in (logging, flying):
        cf.watched = False
        step(cf, REST_AFTER_S + 0.5, every=0.01)
        assert not cf.resting
    assert logging.usd.logging and flying.body.flying
    moved = SimCrazyflie(load(FOUR), tmp_path / "c")
    moved.watched = False
    step(moved, REST_AFTER_S + 0.5, every=0.01)
    assert moved.resting
    moved.body.put_down((0.5, 0.5, 0.0), 0.0)
    step(moved, 0.01, every=0.01)
    assert not moved.resting  # moved: it tracks the body again (as one that never rested,
    step(moved, 3.0, every=0.01)  # within two seconds of a jump of this size)
    assert _error_mm(moved) < STANDING_MM


@pytest.mark.dataset
def test_a_mock_playing_a_recording_does_not_rest(tmp_path):
    path = smallest_log("lh2_crossingBeam_jitter")
    if path is None:
        pytest.skip("no lh2_crossingBeam_jitter in this dataset")
    cf = SimCrazyflie(load(SCENES / "default.yaml"), tmp_path / "card", build="2021")
    deck = attach_replay(cf, path, path.parent / "system-config.yaml")
    cf.watched = False
    step(cf, REST_AFTER_S + 0.5, every=0.01)
    assert not cf.resting and deck._k > 0 and not deck.finished


@pytest.mark.timeout(120)
@pytest.mark.parametrize("link", ["udp", "radio"])
def test_a_served_mock_rests_until_cflib_connects(tmp_path, tmp_path_factory, request, link):
    """On the wall clock (moved on by the test so no one waits for it): no client, and the
    Crazyflie rests; cflib connects (over UDP, or the virtual Crazyradio) and logs the
    estimate, which is where the body stands."""
    jump = [0.0]
    radio = {}
    if link == "radio":
        request.getfixturevalue("virtual_crazyradio")
        radio = {"radio": RADIO, "conditions": AirConditions(rtt_ms=0.5)}
    with mock_server(tmp_path, clock=lambda: time.monotonic() + jump[0],
                     health=Health(lambda line: None), **radio) as mock:
        jump[0] += REST_AFTER_S + 1.0
        mock.wait(REST_AFTER_S + 0.5)
        assert mock.cf.resting
        truth = mock.cf.pose(mock.cf.t)
        config = LogConfig("estimate", period_in_ms=100)
        for axis in "xyz":
            config.add_variable(f"stateEstimate.{axis}", "float")
        uri = RADIO.uri() if radio else mock.uri
        cache = str(tmp_path_factory.getbasetemp() / "rest-toc-cache")  # one TOC fetch for both
        with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=cache)) as scf, \
                SyncLogger(scf, config) as logger:
            for k, (_, values, _) in enumerate(logger):
                position = np.array([values[f"stateEstimate.{a}"] for a in "xyz"])
                assert np.linalg.norm(position - truth) * 1000 < STANDING_MM
                if k == 5:
                    break
            assert not mock.cf.resting
