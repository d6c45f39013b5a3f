"""Two firmware builds: 2026.08 (a Crazyflie bought today) and 2021 (the dataset's).

Each links its own triggers in its own order, skips a config.txt event it lacks as
``usddeck.c`` does, reports its version tag, and logs its Lighthouse data in its own
triggers; the analysis tells the build from a log's header and reads 2026.08's onboard
estimates (``estPosition`` with ``lighthouse.x/y/z/delta``, the EKF's ``stateEstimate``).
"""
from __future__ import annotations

from dataclasses import replace

import pytest

import lhlink
from support import dataset_logs, mock_server, run
from lhlink.protocol.errors import LogFieldError
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, SceneError, load
from lhlink.mock.server import CARD_CONFIGS
from lhlink.protocol import usdlog
from lhlink.protocol.crtp import Packet, Platform, Port
from lhlink.protocol.events import (BUILD_TRIGGERS, LIGHTHOUSE_EVENTS, POSITION_SOURCE_LIGHTHOUSE,
                                    TRIGGERS, build_of_log, event_ids)
from lhlink.protocol.firmware import (BUILD_TAGS, BUILDS, DATASET_BUILD, FIRMWARE_RELEASE,
                                      build_of_tag)
from lhlink.protocol.usdlog import FIXED_FREQUENCY_ID, EventType, Field, LogWriter
from lhlink.estimate import registry
from lhlink.estimate.series import CROSSING_BEAM, EKF, log_build, onboard

GONE = {"lhAngle", "lhUartFrame", "lhCrossingBeam"}  # the dataset's, which 2026.08 no longer has


# --- the builds' tables ------------------------------------------------------------------------

def test_each_build_links_triggers_of_known_payloads_in_its_order():
    assert DATASET_BUILD == registry.DATASET_BUILD == "2021"  # importable where it was
    assert BUILDS[0] == FIRMWARE_RELEASE == "2026.08"  # the default first
    for build in BUILDS:
        assert set(BUILD_TRIGGERS[build]) <= set(TRIGGERS)
        assert len(set(BUILD_TRIGGERS[build])) == len(BUILD_TRIGGERS[build])
        assert event_ids(build)["activeMarkerModeChanged"] == 0  # deck/ is linked first
    assert not GONE & set(BUILD_TRIGGERS[FIRMWARE_RELEASE])
    # 2026.08: activeMarkerDeck.o, then estimator.o's twelve in the order the dataset's flow log
    # shows them (estAcceleration before estBarometer before estFlow, estGyroscope, estTOF)
    ids = event_ids(FIRMWARE_RELEASE)
    assert ids["estAcceleration"] < ids["estBarometer"] < ids["estFlow"] < ids["estGyroscope"] \
        < ids["estTOF"] and len(ids) == 13
    assert (ids["estPosition"], ids["estSweepAngle"]) == (8, 9)
    # 2021: today's order, as the dataset's crossing-beam logs number them
    assert BUILD_TRIGGERS[DATASET_BUILD][:5] == ("activeMarkerModeChanged", "lhAngle",
                                                 "lhUartFrame", "lhCrossingBeam", "estSweepAngle")


@pytest.mark.parametrize("tag, build", [
    ("2026.08", FIRMWARE_RELEASE), ("2026.08 +12", FIRMWARE_RELEASE), ("2021.06", DATASET_BUILD),
    ("2021.03 +120", DATASET_BUILD), ("2025.12.1", None), ("NA", None), ("", None),
    ("2026.08\0\0", FIRMWARE_RELEASE), ("2026.08-rc1", FIRMWARE_RELEASE)])
def test_a_version_tag_names_its_build(tag, build):
    assert build_of_tag(tag) == build


@pytest.mark.parametrize("events, build", [
    ({"activeMarkerModeChanged": 0, "lhAngle": 1, "lhUartFrame": 2, "lhCrossingBeam": 3},
     DATASET_BUILD),
    # the dataset's flow recording: another 2021 link order, told by its lhAngle
    ({"fixedFrequency": 0xFFFF, "activeMarkerModeChanged": 12, "lhAngle": 13, "estGyroscope": 5},
     DATASET_BUILD),
    ({"activeMarkerModeChanged": 0, "estPosition": 8, "estSweepAngle": 9}, FIRMWARE_RELEASE),
    ({"activeMarkerModeChanged": 0, "estSweepAngle": 4}, DATASET_BUILD),
    ({"activeMarkerModeChanged": 0}, None),  # both builds give it id 0
    ({"fixedFrequency": 0xFFFF}, None),
    ({"estPosition": 3}, None),  # neither order
])
def test_a_log_header_names_its_build(events, build):
    assert build_of_log(events) == build


@pytest.mark.dataset
def test_every_dataset_log_is_the_2021_builds():
    logs = dataset_logs()
    assert logs
    for path in logs:
        assert log_build(usdlog.load(path)) == DATASET_BUILD, path


# --- the mock's card, its version, its scene ---------------------------------------------------

def _scene(build: str):
    return replace(load(DEFAULT_SCENE), firmware=build)


def _console(cf) -> str:
    return b"".join(pk.data for pk in cf.outbox if pk.port == Port.CONSOLE).decode()


def _record(tmp_path, build: str, config: str, seconds: float = 1.0) -> tuple[SimCrazyflie, usdlog.UsdLog]:
    (tmp_path / "config.txt").write_text(config)
    cf = SimCrazyflie(_scene(build), tmp_path)
    cf.set_param("lighthouse.method", 0)
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    cf.advance(cf.t + seconds)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    return cf, usdlog.loads(cf.usd.last_closed)


SKIPPING = ("1\n1024\nlog\n0\non:activeMarkerModeChanged\non:lhCrossingBeam\nlighthouse.x\n"
            "no.such\non:lhAngle\non:estSweepAngle\nlighthouse.nope\n")


def test_2026_08s_card_skips_the_datasets_triggers_as_usddeck_c(tmp_path):
    cf, log = _record(tmp_path, FIRMWARE_RELEASE, SKIPPING)
    console = _console(cf)
    # usdLogTask: "Unknown event %s" for each, the skipped block's lines read past in silence
    assert "uSD: Unknown event lhCrossingBeam\n" in console and "uSD: Unknown event lhAngle\n" in console
    assert "no.such" not in console and "uSD: Unknown log variable lighthouse.nope\n" in console
    ids = {t.name: t.id for t in log.event_types}
    assert ids == {"activeMarkerModeChanged": 0, "estSweepAngle": 9}
    assert log_build(log) == FIRMWARE_RELEASE


def test_the_2021_cards_log_is_todays(tmp_path):
    cf, log = _record(tmp_path, DATASET_BUILD, SKIPPING.replace("lighthouse.x\nno.such\n", ""))
    assert "Unknown event" not in _console(cf)
    ids = {t.name: t.id for t in log.event_types}
    assert ids == {"activeMarkerModeChanged": 0, "lhCrossingBeam": 3, "lhAngle": 1,
                   "estSweepAngle": 4}
    assert "lhAngle" in log and "lhCrossingBeam" in log  # the 2021 deck's path logs them
    assert log_build(log) == DATASET_BUILD


@pytest.mark.parametrize("build", BUILDS)
def test_the_mock_reports_its_builds_version_tag_and_writes_its_card(tmp_path, build):
    with mock_server(tmp_path, scene=_scene(build)) as mock:
        assert (mock.card / "config.txt").read_bytes() == CARD_CONFIGS[build].read_bytes()
        with mock.lock:
            replies = mock.cf.handle(Packet(Port.PLATFORM, Platform.VERSION,
                                            bytes([Platform.VERSION_GET_FIRMWARE])))
        versions = [pk for pk in replies if pk.port == Port.PLATFORM]
        # platformservice.c: the command, then V_STAG as strncpy leaves it (no terminator)
        assert versions[0].data == bytes([Platform.VERSION_GET_FIRMWARE]) + BUILD_TAGS[build].encode()
        assert f"SYS: Build {BUILD_TAGS[build]} " in _console(mock.cf) + "".join(
            pk.data.decode() for pk in replies if pk.port == Port.CONSOLE)


@pytest.mark.parametrize("build", BUILDS)
def test_status_says_which_build_it_talks_to(tmp_path, capsys, build):
    with mock_server(tmp_path, scene=_scene(build)) as mock:
        code, out, _ = run(capsys, "status", mock.uri)
    assert code == 0
    assert out.splitlines()[0] == (f"{mock.uri}: firmware {BUILD_TAGS[build]} (build {build}), "
                                   "CRTP protocol 12")


@pytest.mark.parametrize("line, build", [("", FIRMWARE_RELEASE), ("firmware: 2021", DATASET_BUILD),
                                         ("firmware: '2021'", DATASET_BUILD),
                                         ("firmware: 2026.08", FIRMWARE_RELEASE)])
def test_a_scene_names_its_build(tmp_path, line, build):
    path = tmp_path / "scene.yaml"
    path.write_text(f"like: {DEFAULT_SCENE}\nsystem_config: {DEFAULT_SCENE.parent}/"
                    f"default-system-config.yaml\n{line}\n")
    scene = load(path)
    assert scene.firmware == build and scene.deck_model().startswith(f"firmware {build}: ")


@pytest.mark.parametrize("value", ["2024.10", "'2026'", "[2021]", "true"])
def test_a_scene_naming_another_build_is_refused(tmp_path, value):
    path = tmp_path / "scene.yaml"
    path.write_text(f"system_config: {DEFAULT_SCENE.parent}/default-system-config.yaml\n"
                    f"firmware: {value}\n")
    with pytest.raises(SceneError, match=r"scene.yaml: firmware .*: one of 2026.08, 2021"):
        load(path)


# --- 2026.08's logs in the analysis --------------------------------------------------------------

LH = LIGHTHOUSE_EVENTS[FIRMWARE_RELEASE]
STATE = tuple(Field(f"stateEstimate.{a}", "f") for a in "xyz")


def _log_2026_08(crossing_beam: bool, beam_variables=LH.crossing_beam_variables) -> bytes:
    """A 2026.08 recording as its card writes it (the build's ids), with the protocol's writer:
    100 Hz state, and either estPosition at 30 Hz (crossing beam: the Lighthouse's, and a
    location-service one between them) or estSweepAngle (the EKF)."""
    ids = event_ids(FIRMWARE_RELEASE)
    position = EventType(ids["estPosition"], "estPosition",
                         (Field("source", "B"),) + tuple(Field(v, "f") for v in beam_variables))
    sweep = EventType(ids["estSweepAngle"], "estSweepAngle",
                      tuple(Field(n, t) for n, t in TRIGGERS["estSweepAngle"]))
    led = EventType(0, "activeMarkerModeChanged", (Field("mode", "B"),))
    writer = LogWriter(2, (EventType(FIXED_FREQUENCY_ID, "fixedFrequency", STATE), led, position,
                           sweep))
    writer.add("activeMarkerModeChanged", 1_000_000, [1])
    for k in range(300):  # 3 s
        t_us = 1_000_000 + 10_000 * k
        writer.add("fixedFrequency", t_us, [0.1, 0.2, 0.3])
        if crossing_beam and k % 3 == 0:
            values = {"lighthouse.x": 1.0 + k / 1000, "lighthouse.y": 2.0, "lighthouse.z": 0.5,
                      "lighthouse.delta": 0.002}
            writer.add("estPosition", t_us + 500,
                       [POSITION_SOURCE_LIGHTHOUSE] + [values[v] for v in beam_variables])
            writer.add("estPosition", t_us + 700, [0] + [9.0] * len(beam_variables))
        elif not crossing_beam:
            writer.add("estSweepAngle", t_us + 300, [k % 4, 0, k % 2, 0.52, 0.1])
    writer.add("activeMarkerModeChanged", 4_000_000, [0])
    return writer.finish()


def test_2026_08s_crossing_beam_is_read_from_est_position():
    log = lhlink.decode(_log_2026_08(True))
    assert lhlink.log_build(log) == FIRMWARE_RELEASE
    series = lhlink.onboard(log)
    assert series.kind == CROSSING_BEAM and len(series) == 100  # the location service's left out
    assert series.position[0] == pytest.approx([1.0, 2.0, 0.5]) and series.delta[0] == \
        pytest.approx(0.002)
    assert series.t_ms[1] - series.t_ms[0] == pytest.approx(30.0)


def test_2026_08s_ekf_is_the_state_and_its_gaps_come_from_est_sweep_angle():
    log = lhlink.decode(_log_2026_08(False))
    series = lhlink.onboard(log)
    assert series.kind == EKF and len(series) == 300 and series.delta is None
    assert len(series.angle_t_ms) == 300 and series.angle_t_ms[0] == pytest.approx(1000.3)


def test_est_position_without_the_crossing_beams_variables_is_named():
    log = lhlink.decode(_log_2026_08(True, ("lighthouse.x", "lighthouse.y", "lighthouse.z")))
    with pytest.raises(LogFieldError, match="its estPosition events have no 'lighthouse.delta'"):
        onboard(log)


def test_analyze_names_the_build_of_a_folders_logs(tmp_path, capsys):
    folder = tmp_path / "cb"
    folder.mkdir()
    (folder / "log00").write_bytes(_log_2026_08(True))
    (result,) = lhlink.analyze(folder)
    assert result.builds == [FIRMWARE_RELEASE] and result.files[0].build == FIRMWARE_RELEASE
    assert result.precision.freq_mean_hz == pytest.approx(1000 / 30)  # estPosition: 33 Hz
    code, out, _ = run(capsys, "analyze", folder)
    table2 = out.split("Table III")[0]
    assert "cb                               1" in table2 and table2.rstrip().endswith(
        FIRMWARE_RELEASE)
