"""Swarms: swarm files, the mock's room of several Crazyflies, a session of four, its
interruption, and the separations analysis.

The four mocks run in this process; the lhlink commands run as a user runs them, in a process
of their own. The sessions run on udp:// (their radio addresses, through the virtual
Crazyradio, serve cflib's sbs_swarm.py in test_cflib_examples.py). With $LHLINK_SLOW_TESTS set,
the recording runs again over radio:// with all four sharing one virtual Crazyradio: 2 minutes
more here, four simulations and their radio chips sharing one interpreter.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from lhlink.analysis.core.separation import MAX_GAP_S, separation
from lhlink.cli.main import main
from lhlink.device.swarm import SWARM_GROUP
from lhlink.mock.decks.lighthouse import shadowed
from lhlink.radio.air import AIR_ENV, AirConditions, RadioAddress
from lhlink.radio.install import environment
from lhlink.mock.scene import DEFAULT_SCENE, load
from lhlink.mock.swarm import Swarm
from lhlink.protocol.firmware import DATASET_BUILD
from lhlink.protocol import swarm as swarm_file
from lhlink.protocol import usdlog

FIRST = RadioAddress.parse("20/2M/E7E7E7E701")


def test_swarm_files_round_trip_and_bad_lines_are_named():
    members = [swarm_file.Member("cf1", "radio://0/20/2M/E7E7E7E701", (-0.25, 0.0, 0.0)),
               swarm_file.Member("cf2", "radio://0/20/2M/E7E7E7E702", (0.25, 0.0, 0.5))]
    assert swarm_file.loads(swarm_file.dumps(members)) == members
    assert swarm_file.loads("# two\ncf1 udp://127.0.0.1:1\n\ncf2 udp://127.0.0.1:2 # b\n")[1] == \
        swarm_file.Member("cf2", "udp://127.0.0.1:2")
    for text, message in [("cf1 radio://0/20\ncf1 radio://0/21\n", "name cf1 listed twice"),
                          ("cf1 radio://0/20 1 2\n", "swarm file:1: expected NAME URI"),
                          ("a b\n", "'b' is not a URI"), ("\n# none\n", "no Crazyflie"),
                          ("cf1 radio://0/20\ncf2 radio://0/21 0 x 0\n", "swarm file:2: the offset")]:
        with pytest.raises(swarm_file.SwarmFileError, match=message):
            swarm_file.loads(text)
    assert swarm_file.row(4, 0.5) == [(-0.75, 0.0, 0.0), (-0.25, 0.0, 0.0), (0.25, 0.0, 0.0),
                                      (0.75, 0.0, 0.0)]


def test_a_body_between_a_station_and_sensors_shadows_them():
    station = np.array([0.0, 0.0, 2.0])
    sensors = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.2, 0.0], [1.0, 1.0, 0.0]])
    between = [np.array([0.0, 0.0, 1.0])]
    assert shadowed(station, sensors, between).tolist() == [True, True, False, False]
    behind = [np.array([0.0, 0.0, -0.5])]  # beyond the sensors, seen from the station
    assert not shadowed(station, sensors, behind).any()


def test_the_separation_of_two_tracks_is_measured_on_the_camera_clock():
    t = np.arange(0.0, 10.0, 0.01)
    a = np.c_[np.zeros_like(t), np.zeros_like(t), np.ones_like(t)]
    b = np.c_[1.0 - 0.05 * t, np.zeros_like(t), np.ones_like(t)]  # closes from 1.0 m to 0.5 m
    estimate_b = b + [0.02, 0.0, 0.0]  # b believes itself 2 cm further away than it is
    pair = separation("a", "b", (t, a), (t, b), (t, a), (t, estimate_b))
    assert pair.true_min_m == pytest.approx(0.5005, abs=1e-3)
    assert pair.estimated_min_m == pytest.approx(0.5205, abs=1e-3)
    assert pair.worst_underestimate_m == pytest.approx(-0.02, abs=1e-6)  # never closer than said
    closer = separation("a", "b", (t, a), (t, b), (t, a), (t, b - [0.03, 0.0, 0.0]))
    assert closer.worst_underestimate_m == pytest.approx(0.03, abs=1e-6)


def _lhlink(*argv, timeout=600, **popen):
    """An lhlink command in a process of its own, with the virtual Crazyradio hook."""
    env = dict(os.environ, **environment(1))
    return subprocess.Popen([sys.executable, "-m", "lhlink.cli.main", *map(str, argv)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def _uris(swarm, link: str = "udp") -> list[str]:
    return [server.radio_uri if link == "radio" else server.uri for server in swarm.servers]


CARD_CONFIG = """1
4096
log
0
on:fixedFrequency
100
1
stateEstimate.x
stateEstimate.y
stateEstimate.z
on:activeMarkerModeChanged
on:lhCrossingBeam
"""
"""The packaged card's config without the raw angles and the IMU: a fifth of the bytes to
download, still the estimates and the LED events the analysis needs."""


@pytest.fixture(scope="module")
def swarm(tmp_path_factory):
    """Four Crazyflies in one room (also at radio://0/20/2M/E7E7E7E701..04), one air folder and
    one TOC cache for the module's sessions (only the first connection fetches the TOC)."""
    base = tmp_path_factory.mktemp("swarm")
    patch = pytest.MonkeyPatch()
    patch.setenv(AIR_ENV, str(base / "air"))
    patch.setenv("XDG_CACHE_HOME", str(base / "xdg"))
    for k in range(4):
        (base / "cards" / f"cf{k}").mkdir(parents=True)
        (base / "cards" / f"cf{k}" / "config.txt").write_text(CARD_CONFIG)
    scene = load(DEFAULT_SCENE)  # motion capture at 100 Hz: a third of the bytes to download
    # the dataset's build, whose card logs the crossing beam as lhCrossingBeam
    scene = replace(scene, mocap=replace(scene.mocap, rate_hz=100.0), firmware=DATASET_BUILD)
    with Swarm(4, scene=scene, card=base / "cards", port=0, radio=FIRST,
               conditions=AirConditions(rtt_ms=0.5)) as mocks:
        yield mocks
    patch.undo()


def _session(swarm, out, *extra, link="udp"):
    return _lhlink("session", *_uris(swarm, link), "--out", out, *extra, "--timeout", "60",
                   "--op-timeout", "20")




VELOCITY = 1.0  # m/s, the swarm flight's mean speed between set points


def _go_to_times(servers) -> list[list[float]]:
    """Per member, the simulated times its high-level planner takes each go-to, from now on."""
    times = []
    for server in servers:
        planner, seen = server.cf.stabilizer.planner, []

        def go_to(t, *args, take=planner.go_to, seen=seen):
            seen.append(t)
            return take(t, *args)
        planner.go_to = go_to
        times.append(seen)
    return times


@pytest.mark.parametrize("link", ["udp", pytest.param("radio", marks=pytest.mark.slow)])
def test_a_swarm_of_four_records_stationary_and_flying_and_each_is_aligned(swarm, tmp_path, capsys,
                                                                           link):
    if not any(s.cf.flight_s for s in swarm.servers):  # the module's first flight: the start
        assert [s.cf.body.position(0)[0] for s in swarm.servers] == \
            pytest.approx([0.1 + dx for dx, _, _ in swarm_file.row(4, 0.5)])  # scene's start
    kinds = (("stationary", ["--duration", "1"]),
             ("flight", ["--fly", "sweep", "--velocity", str(VELOCITY), "--duration", "4"]))
    go_tos = _go_to_times(swarm.servers)
    try:
        for kind, extra in kinds:
            run = _session(swarm, tmp_path / kind, *extra, link=link)
            out, err = run.communicate(timeout=600)
            assert run.returncode == 0, err[-3000:]
            assert all(not s.cf.usd.logging and s.cf.led_mode == 0 for s in swarm.servers)
            # landed for the supervisor before the link closed: a link closed while it still
            # counts a flight starves the commander's watchdog, and the Crazyflie locks
            assert not any(s.cf.stabilizer.supervisor.is_flying for s in swarm.servers)
    finally:
        for server in swarm.servers:
            del server.cf.stabilizer.planner.go_to  # the planner's own again
    # the flight's commands went to the swarm's group, which every member joined
    assert [s.cf.stabilizer.planner.group_mask for s in swarm.servers] == [SWARM_GROUP] * 4
    for kind, _ in kinds:
        members = swarm_file.load(tmp_path / kind / swarm_file.FILE_NAME)
        assert [m.name for m in members] == ["cf0", "cf1", "cf2", "cf3"]
        for member in members:
            log = usdlog.load(tmp_path / kind / member.name / "log00")
            assert log.crc_ok and log["activeMarkerModeChanged"]["mode"].tolist() == [1, 0]
            assert (tmp_path / kind / member.name / "mocap00.npy").stat().st_size > 0
    code = main(["analyze", str(tmp_path / "flight"), "--json", str(tmp_path / "swarm.json")])
    text = capsys.readouterr().out
    assert code == 0, text
    result = json.loads((tmp_path / "swarm.json").read_text())
    means = {name: folder["files"]["log00"]["mean_m"] for name, folder in result["folders"].items()}
    assert sorted(means) == ["cf0", "cf1", "cf2", "cf3"]
    # a single Crazyflie in the same scene (lhlink demo's flight, docs/results.md) is accurate to a few mm
    assert all(mean < 0.01 for mean in means.values()), means
    pairs = result["swarms"][str(tmp_path / "flight")]
    assert len(pairs) == 6 and "Swarm" in text
    worst = {name: folder["files"]["log00"]["max_m"] for name, folder in result["folders"].items()}
    # the members take each set point when their links bring it: a busy machine delays one
    # member's by tenths of a second, which the set points' peak speed (a go-to's polynomial
    # peaks at under twice its mean) turns into that member's lag behind the others
    skew = max(max(t) - min(t) for t in zip(*go_tos))
    for pair in pairs:
        if int(pair["b"][-1]) == int(pair["a"][-1]) + 1:  # neighbours, 0.5 m apart in step
            # in step up to that lag (and 0.1 m the controllers follow their set points within)
            assert 0.5 - 2 * VELOCITY * skew - 0.1 < pair["true_min_m"] <= 0.55, skew
        # the separations differ by at most the two errors (triangle inequality), plus what
        # interpolating each member's estimates (the deck's ~20 irregular ones a second) across
        # the longest gap the resampling bridges (0.1 s) can cut off a turn flown at VELOCITY: a
        # quarter of the 0.1 m flown, each
        bound = worst[pair["a"]] + worst[pair["b"]] + 2 * VELOCITY * MAX_GAP_S / 4
        assert abs(pair["estimated_min_m"] - pair["true_min_m"]) <= bound
        assert pair["worst_underestimate_m"] <= bound


def test_interrupting_a_swarm_session_leaves_all_four_with_logging_and_leds_off(swarm, tmp_path):
    run = _session(swarm, tmp_path / "s", "--duration", "600")
    deadline = time.monotonic() + 300
    while not all(s.cf.led_mode == 1 for s in swarm.servers):  # all four recording
        assert run.poll() is None and time.monotonic() < deadline, run.stderr.read()[-3000:]
        time.sleep(0.1)
    run.send_signal(signal.SIGINT)
    out, err = run.communicate(timeout=600)
    assert run.returncode == 0, err[-3000:]
    assert all(not s.cf.usd.logging and s.cf.led_mode == 0 for s in swarm.servers)
    assert out.count("(interrupted)") == 4
    for k in range(4):
        assert usdlog.load(tmp_path / "s" / f"cf{k}" / "log00").crc_ok


def test_session_refuses_a_bad_swarm_before_connecting(tmp_path, capsys):
    bad = tmp_path / "swarm.txt"
    bad.write_text("cf1 radio://0/20/2M/E7E7E7E701\ncf1 radio://0/20/2M/E7E7E7E702\n")
    cases = [(["--swarm", str(bad)], "name cf1 listed twice"),
             (["--swarm", str(tmp_path / "none.txt")], "No such file"),
             (["udp://127.0.0.1:1", "udp://127.0.0.1:1"], "listed twice"),
             ([], "give the Crazyflie's URI"),
             (["udp://127.0.0.1:1", "--swarm", str(bad)], "not both")]
    for argv, message in cases:
        assert main(["session", *argv, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
