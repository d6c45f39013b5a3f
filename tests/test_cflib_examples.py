"""cflib's own example scripts, unmodified, against the mock: each completes doing what it says.

The scripts come from a clone of ``bitcraze/crazyflie-lib-python`` named by
``$CFLIB_REPO`` (docs/testing.md, "cflib's examples and system tests"); without it
these tests are skipped. Each runs in its own process with ``CFLIB_URI``
pointing at a mock served here, so the scripts' real-time sleeps are theirs:
once on ``udp://``, once on ``radio://`` through a virtual Crazyradio that
the script's Python gets from the environment, as ``lhlink mock -- COMMAND``
gives it; and each against every firmware build the mock runs
(``protocol.firmware.BUILDS``).
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from dataclasses import replace

import pytest

from support import CFLIB_REPO, build_scene
from lhlink.mock.scene import DEFAULT_SCENE, load
from lhlink.radio.air import AIR_ENV, RadioAddress
from lhlink.radio.install import environment
from lhlink.mock.server import MockServer
from lhlink.mock.swarm import Swarm
from lhlink.protocol.firmware import BUILDS

pytestmark = pytest.mark.cflib


class Flight:
    """The highest and the last height of the simulated body while a script runs."""

    def __init__(self, mock):
        self.mock, self.max_z, self.max_xy = mock, 0.0, 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self):
        start = None
        while not self._stop.wait(0.05):
            p = self.mock.cf.pose(self.mock.cf.t)
            start = p if start is None else start
            self.max_z = max(self.max_z, float(p[2]))
            self.max_xy = max(self.max_xy, float(abs(p[:2] - start[:2]).max()))

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return float(self.mock.cf.pose(self.mock.cf.t)[2])


RADIO = RadioAddress.parse("80/2M/E7E7E7E7E7")


@pytest.fixture(params=[(b, link) for b in BUILDS for link in ("udp", "radio")],
                ids=lambda param: "-".join(param))
def example(request, tmp_path, monkeypatch):
    """Run one example script against a mock of a build, on ``udp://`` or through a virtual
    Crazyradio."""
    build, link = request.param
    on_radio = link == "radio"
    if on_radio:
        monkeypatch.setenv(AIR_ENV, str(tmp_path / "air"))  # this test's own air

    def run(script: str, *args, scene=None, timeout=240):
        scene = build_scene(build) if scene is None else replace(scene, firmware=build)
        with MockServer(scene=scene, port=0, card=tmp_path / "card",
                        radio=RADIO if on_radio else None) as mock:
            flight = Flight(mock)
            env = dict(os.environ, CFLIB_URI=RADIO.uri() if on_radio else mock.uri)
            if on_radio:
                env.update(environment(1))
            result = subprocess.run([sys.executable, script, *args], cwd=CFLIB_REPO / "examples",
                                    env=env, capture_output=True, text=True, timeout=timeout)
            final_z = flight.stop()
            return result, mock, flight, final_z
    return run


def test_basicparam_reads_every_parameter_and_writes_one(example):
    result, mock, _, _ = example("parameters/basicparam.py")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Have fetched all parameter values." in result.stdout
    assert "Read back: pid_attitude.pitch_kd=0.1234" in result.stdout
    assert mock.cf.params.by_name("pid_attitude.pitch_kd").get() == pytest.approx(0.1234)


def test_sbs_connect_log_param_sets_the_estimator(example):
    result, mock, _, _ = example("step-by-step/sbs_connect_log_param.py")
    assert result.returncode == 0, result.stderr[-2000:]
    assert mock.cf.params.by_name("stabilizer.estimator").get() == 1


@pytest.mark.parametrize("script", ["logging/basiclog.py", "logging/basiclog_sync.py"])
def test_logging_examples_stream_the_state(example, script):
    result, _, _, _ = example(script)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = [line for line in result.stdout.splitlines() if "stabilizer.roll" in line]
    assert len(lines) >= 10


def test_persistent_params_store_and_clear(example):
    result, mock, _, _ = example("parameters/persistent_params.py")
    assert result.returncode == 0, result.stderr[-2000:]
    out = result.stdout
    assert "Persisted ring.effect!" in out and "Cleared ring.effect!" in out
    assert "is_stored=True" in out and out.rstrip().endswith("stored_value=None)")
    assert mock.cf.storage.get("prm/ring.effect") is None


def test_persistent_params_from_file(example, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("params:\n  activeMarker.back:\n    default_value: 3\n    is_stored: true\n"
                      "    stored_value: 30\ntype: persistent_param_state\nversion: '1'\n")
    result, mock, _, _ = example("parameters/persistent_params_from_file.py",
                                     "-f", str(params))
    assert result.returncode == 0, result.stderr[-2000:]
    assert mock.cf.storage.get("prm/activeMarker.back") == bytes([30])


@pytest.mark.parametrize("script, height", [("autonomy/autonomous_sequence.py", 1.1),
                                            ("autonomy/autonomous_sequence_high_level.py", 0.9),
                                            ("autonomy/motion_commander_demo.py", 0.4)])
def test_flight_examples_fly_and_land(example, script, height):
    result, _, flight, final_z = example(script)
    assert result.returncode == 0, result.stderr[-2000:]
    assert flight.max_z > height and final_z < 0.05


def test_sbs_motion_commander_flies_with_a_flow_deck(example):
    scene = load(DEFAULT_SCENE)
    scene.decks = scene.decks + ("flow2",)  # the script refuses to fly without one
    result, _, flight, final_z = example("step-by-step/sbs_motion_commander.py",
                                             scene=scene)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Deck is attached!" in result.stdout
    # the script's main only takes off to 0.5 m, hovers and lands in place
    assert 0.4 < flight.max_z < 0.6 and flight.max_xy < 0.1 and final_z < 0.05


@pytest.mark.parametrize("build", BUILDS)
def test_sbs_swarm_flies_four_mocks_at_its_hard_coded_radio_addresses(build, tmp_path,
                                                                     monkeypatch):
    """``sbs_swarm.py`` names radio://0/20/2M/E7E7E7E701..04: a swarm of four listens there."""
    monkeypatch.setenv(AIR_ENV, str(tmp_path / "air"))
    with Swarm(4, scene=build_scene(build), port=0, card=tmp_path / "cards",
               radio=RadioAddress.parse("20/2M/E7E7E7E701"),
               spacing_m=0.4) as swarm:  # one room, one thread: four radio chips answering
        mocks = swarm.servers
        flights = [Flight(mock) for mock in mocks]
        env = dict(os.environ, **environment(1))
        result = subprocess.run([sys.executable, "step-by-step/sbs_swarm.py"], cwd=CFLIB_REPO / "examples",
                                env=env, capture_output=True, text=True, timeout=300)
        finals = [flight.stop() for flight in flights]
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Estimators have been reset" in result.stdout
    assert all(f.max_z > 0.9 for f in flights) and all(z < 0.05 for z in finals)
    assert all(f.max_xy > 0.3 for f in flights)  # each flew its sequence
