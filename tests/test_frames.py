"""LH2 crossing beam from the deck's raw FPGA frames: the firmware's pulse processor rule by rule
on frames built from known angles, and against what the dataset's firmware logged."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import SCENE_CONFIG, dataset_logs
from lhlink.analysis.core.metrics import precision
from lhlink.cli.main import main
from lhlink.estimate import frames, registry
from lhlink.estimate.constants import N_SENSORS
from lhlink.estimate.registry import LH1_FIRMWARE, LH2_FIRMWARE, RELAXED, THREE_SENSOR
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import system_config, usdlog
from lhlink.protocol.firmware import DATASET_BUILD
from lhlink.protocol.usdlog import EventType, Field, LogWriter

UART = EventType(3, "lhUartFrame", (Field("sensor", "B"), Field("basestation", "B"),
                                    Field("offset", "I"), Field("timestampFPGA", "I"),
                                    Field("timestamp2FPGA", "I")))
SYSTEM = LighthouseSystem.from_config(system_config.load(SCENE_CONFIG))
# sweep angles of four sensors (rad): first and second sweep, as calculateAngles reads them back
ANGLES = {0: np.array([[0.10, 0.30], [0.11, 0.31], [0.12, 0.29], [0.13, 0.30]]),
          1: np.array([[-0.20, 0.05], [-0.21, 0.06], [-0.19, 0.04], [-0.20, 0.07]])}


def offsets_of(channel: int, sweep: int) -> np.ndarray:
    """Ticks since the rotor's zero at which each sensor is hit (calculateAngles inverted)."""
    period = frames.CYCLE_PERIODS[channel]
    shift = np.pi - np.pi / 3 if sweep == 0 else np.pi + np.pi / 3
    return np.round((ANGLES[channel][:, sweep] + shift) * period / (2 * np.pi)).astype(int)


def sweep_frames(channel, sweep, ts0, t_us, offsets_at=(3,), drop=(), order=(0, 1, 2, 3),
                 decoded=True):
    """One sweep's frames: the first frame's channel undecoded (as the FPGA reports it), the
    beam-word offset on the sensors in ``offsets_at``, the sensors in ``drop`` not hit; not
    ``decoded``: the beam word decoded at no sensor (no channel, no offset anywhere)."""
    rows = []
    offsets = offsets_of(channel, sweep)
    for k, sensor in enumerate(s for s in order if s not in drop):
        ts = (ts0 + offsets[sensor]) & frames.MASK
        offset = int(offsets[sensor]) if sensor in offsets_at and decoded else 0
        seen = channel if k and decoded else frames.NO_CHANNEL
        rows.append((t_us + 5 * k, sensor, seen, offset, ts))
    return rows


def revolutions(n=6, change=None):
    """Both stations swept ``n`` times (station 0, then 1, half a period apart), 50 Hz rotors."""
    rows, t_us = [], 1_000_000
    for r in range(n):
        for sweep in (0, 1):
            for channel in (0, 1):
                period = frames.CYCLE_PERIODS[channel]
                ts0 = (r * period + channel * 40_000) & frames.MASK
                t = t_us + r * 20_000 + sweep * 7_000 + channel * 1_700
                kwargs = (change or {}).get((r, sweep, channel), {})
                rows += sweep_frames(channel, sweep, ts0, t, **kwargs)
    return rows


def log_bytes(rows) -> bytes:
    writer = LogWriter(2, (UART,))
    for t_us, sensor, channel, offset, ts in rows:
        writer.add("lhUartFrame", t_us, [sensor, channel, offset, ts, ts + (1 << 28)])
    return writer.finish()


def log_of(rows) -> usdlog.UsdLog:
    return usdlog.loads(log_bytes(rows))


def test_the_firmware_processor_reads_back_the_sweep_angles_of_every_revolution():
    p = frames.PulseProcessor(SYSTEM, LH2_FIRMWARE)
    for f in frames.frames_of(log_of(revolutions())):
        p.feed(f)
    assert len(p.out) == 5  # the last revolution's second sweeps wait for a next group
    for r, (_, stations, raw, sweep_s) in enumerate(p.out):
        assert stations == (0, 1)
        for k in (0, 1):
            assert np.allclose(raw[:, k], ANGLES[k], atol=2 * np.pi / frames.CYCLE_PERIODS[k])
        # when each sweep crossed the deck, from the trigger (station 1's second sweep): ticks
        ticks = np.array([[r * frames.CYCLE_PERIODS[c] + c * 40_000 + offsets_of(c, w).mean()
                           for w in (0, 1)] for c in (0, 1)])
        assert np.allclose(sweep_s, (ticks - ticks[1, 1]) / 24e6, atol=1 / 24e6)


def _state(p: frames.PulseProcessor):
    return (p.groups, p.groups_used, p.pairs,
            [(t, pair, raw.tobytes(), sweep_s.tobytes()) for t, pair, raw, sweep_s in p.out])


def _mangled(seed: int) -> list:
    """Eight revolutions with frames dropped, repeated (workspaces of nine and more), station
    1's revolutions moved next to station 0's (workspaces of eight), frames undecoded, with an
    offset added or lost, sensors out of range, and the FPGA's timestamps wrapping."""
    rng = np.random.default_rng(seed)
    rows = []
    base = int(rng.integers(0, frames.MASK))
    squeezed = rng.random(8) < 0.4  # per revolution
    for i, (t_us, sensor, channel, offset, ts) in enumerate(revolutions(8)):
        pick = rng.random(6)
        if pick[0] < 0.02:
            continue
        if pick[1] < 0.04:
            channel = frames.NO_CHANNEL + int(rng.integers(0, 2))
        if pick[2] < 0.02:
            offset = 0 if offset else int(rng.integers(1, 400_000))
        if pick[3] < 0.01:
            sensor = int(rng.integers(0, 6))
        if (i // N_SENSORS) % 2 and squeezed[i // (4 * N_SENSORS)]:  # a sweep of station 1
            ts -= 35_000  # within reach of station 0's sweep
        ts = (ts + base) & frames.MASK
        rows.append((t_us, sensor, channel, offset, ts))
        if pick[4] < 0.03:
            rows.append((t_us + 1, sensor, channel, offset, (ts + 30) & frames.MASK))
    return rows


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 32 - 1))
def test_the_firmware_rules_on_arrays_leave_the_state_frame_by_frame_does(seed):
    """fed_log groups and checks the frames on arrays: the same workspaces, blocks, pairs and
    triggers, bit for bit, as feeding the processor one frame at a time."""
    log = log_of(_mangled(seed))
    one_by_one = frames.fed(frames.frames_of(log), SYSTEM, LH2_FIRMWARE)
    assert _state(frames.fed_log(log, SYSTEM, LH2_FIRMWARE)) == _state(one_by_one)


@pytest.mark.dataset
def test_the_firmware_rules_on_arrays_leave_the_state_frame_by_frame_does_on_a_real_log():
    logs = dataset_logs("lh2_crossingBeam_jitter")
    if not logs:
        pytest.skip("no lh2_crossingBeam_jitter folder")
    path = min(logs, key=lambda p: p.stat().st_size)
    system = LighthouseSystem.from_config(system_config.load(path.parent / "system-config.yaml"))
    log = usdlog.load(path)
    one_by_one = frames.fed(frames.frames_of(log), system, LH2_FIRMWARE)
    assert len(one_by_one.out) > 100
    assert _state(frames.fed_log(log, system, LH2_FIRMWARE)) == _state(one_by_one)


def test_two_offsets_in_a_block_reject_its_group_in_the_firmware_but_not_relaxed():
    rows = revolutions(change={(2, 1, 1): {"offsets_at": (1, 3)}})  # station 1, third revolution
    firmware = frames.replay_frames(log_of(rows), SYSTEM, LH2_FIRMWARE)
    relaxed = frames.replay_frames(log_of(rows), SYSTEM, RELAXED)
    assert firmware.frames.sweep_pairs == {0: 6, 1: 4} and len(firmware.t_ms) == 4
    assert relaxed.frames.sweep_pairs == {0: 6, 1: 5} and len(relaxed.t_ms) == 5


@pytest.mark.parametrize("sweep", [0, 1])
def test_a_sweep_whose_beam_word_decoded_nowhere_is_placed_by_its_rotor_in_relaxed(sweep):
    """Station 1's sweep of the fourth revolution carries no channel and no offset: the
    firmware loses that revolution's estimate; relaxed projects station 1's rotor from the
    revolution before and reads the same angles back."""
    rows = revolutions(change={(3, sweep, 1): {"decoded": False}})
    firmware = frames.replay_frames(log_of(rows), SYSTEM, LH2_FIRMWARE)
    p = frames.PulseProcessor(SYSTEM, RELAXED)
    for f in frames.frames_of(log_of(rows)):
        p.feed(f)
    assert len(firmware.t_ms) == 4 and len(p.out) == 5
    for _, _, raw, _ in p.out:
        for k in (0, 1):
            assert np.allclose(raw[:, k], ANGLES[k], atol=2 * np.pi / frames.CYCLE_PERIODS[k])


def test_an_undecoded_sweep_with_no_rotor_to_place_it_is_dropped():
    """The first revolution's station-1 sweep undecoded: no earlier revolution of that station
    to project from, so relaxed drops it rather than guess a channel."""
    rows = revolutions(change={(0, 1, 1): {"decoded": False}})
    relaxed = frames.replay_frames(log_of(rows), SYSTEM, RELAXED)
    assert relaxed.frames.sweep_pairs == {0: 6, 1: 4}


def test_a_dropped_hit_costs_the_estimate_except_with_three_sensor_blocks():
    rows = revolutions(change={(1, 0, 0): {"drop": (2,)}})
    counts = {p.name: len(frames.replay_frames(log_of(rows), SYSTEM, p).t_ms)
              for p in (LH2_FIRMWARE, RELAXED, THREE_SENSOR)}
    assert counts == {"firmware": 4, "relaxed": 4, "three-sensor": 5}


def test_an_lh1_config_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "log00").write_bytes(log_bytes(revolutions()))
    lh1 = tmp_path / "lh1.yaml"
    lh1.write_text(SCENE_CONFIG.read_text().replace("systemType: 2", "systemType: 1"))
    code = main(["replay", str(tmp_path / "log00"), "--config", str(lh1), "--estimator",
                 "frames"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and "LH2" in err


@pytest.mark.parametrize("old, new", [
    (["--from-frames", "relaxed"], "--from-frames relaxed is now --estimator frames-relaxed "),
    (["--from-frames", "firmware", "--compensate-motion"], "--from-frames firmware is now "
                                                            "--estimator frames "),
    (["--compensate-motion"], "--compensate-motion is now --estimator frames-compensated")])
def test_the_former_frame_options_are_refused_naming_the_estimator(tmp_path, capsys, old, new):
    (tmp_path / "log00").write_bytes(log_bytes(revolutions()))
    code = main(["replay", str(tmp_path / "log00"), "--config", str(SCENE_CONFIG), *old])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith(f"lhlink replay: {new}")


def _lh2_folder(name):
    logs = [p for p in dataset_logs(name) if "lhUartFrame" in usdlog.load(p)]
    if not logs:
        pytest.skip(f"no {name} log with lhUartFrame events in the dataset here")
    system = LighthouseSystem.from_config(system_config.load(logs[0].parent / "system-config.yaml"))
    return [usdlog.load(p) for p in logs], system


def _pooled(logs, system, processor=None):
    t, p = [], []
    for log in logs:
        if processor is None:
            cb = log["lhCrossingBeam"]
            t.append(cb.timestamp_ms)
            p.append(np.stack([cb["x"], cb["y"], cb["z"]], axis=-1).astype(np.float64))
        else:
            e = frames.replay_frames(log, system, processor)
            t.append(e.t_ms)
            p.append(e.position.astype(np.float64))
    return precision(t, p)


@pytest.mark.dataset
def test_the_firmware_processor_reproduces_the_logged_crossing_beam_rate():
    """The reference is what the dataset's firmware itself logged (its lhCrossingBeam events),
    pooled over the LH2 stationary crossing-beam folder: the paper's frequency figure within
    1 Hz (mean) and 1.5 Hz (std). The replay finds somewhat more estimates than were logged:
    the card's event queue drops some."""
    logs, system = _lh2_folder("lh2_crossingBeam_jitter")
    onboard, replayed = _pooled(logs, system), _pooled(logs, system, LH2_FIRMWARE)
    assert abs(replayed.freq_mean_hz - onboard.freq_mean_hz) <= 1.0
    assert abs(replayed.freq_std_hz - onboard.freq_std_hz) <= 1.5
    assert onboard.samples <= replayed.samples <= 1.3 * onboard.samples


@pytest.mark.dataset
def test_the_relaxed_processor_gives_more_estimates_at_the_onboard_precision():
    logs, system = _lh2_folder("lh2_crossingBeam_jitter")
    onboard, relaxed = _pooled(logs, system), _pooled(logs, system, RELAXED)
    firmware = _pooled(logs, system, LH2_FIRMWARE)
    assert relaxed.per_s >= 1.3 * onboard.per_s and relaxed.per_s > firmware.per_s
    assert relaxed.jitter_mm <= 1.25 * onboard.jitter_mm  # the target: 1.1 (see notes)


@pytest.mark.dataset
def test_estimates_from_frames_are_as_accurate_as_the_onboard_ones_on_moving_files():
    from lhlink.analysis.folders import analyze_folder
    folders = [p.parent for p in dataset_logs("lh2_crossingBeam_*")
               if "jitter" not in p.parent.name]
    if not folders:
        pytest.skip("no moving LH2 crossing-beam folder in the dataset here")
    for folder in sorted(set(folders)):
        onboard, relaxed = (analyze_folder(folder, e) for e in (registry.ONBOARD,
                                                                 registry.FRAMES_RELAXED))
        # the targets, pooled: flight 20/s against the onboard 12.2, hand-held 10.5 vs 7.8
        assert relaxed.precision.per_s >= 1.25 * onboard.precision.per_s, folder.name
        accuracy = {f.name: f.accuracy for f in relaxed.files}
        compensated = {f.name: f.accuracy for f in
                       analyze_folder(folder, registry.FRAMES_COMPENSATED).files}
        for f in onboard.files:
            assert accuracy[f.name].mean_m <= f.accuracy.mean_m + 0.001, (folder.name, f.name)
            # the motion between the sweeps taken back: hand-held 26.4 -> 14.5 mm measured
            assert compensated[f.name].mean_m < accuracy[f.name].mean_m, (folder.name, f.name)


@pytest.mark.parametrize("processor", [LH2_FIRMWARE, THREE_SENSOR], ids=lambda p: p.name)
def test_the_mocks_fpga_frames_give_the_same_estimates_onboard_and_replayed(tmp_path, processor):
    """One code path for both: the mock's deck simulates the FPGA's frames and runs the
    firmware's pulse processor on them; the offline replay of the frames it logged finds
    exactly the estimates it logged."""
    from lhlink.mock.scene import SCENES, _motion, load
    from lhlink.mock.server import MockServer
    still = {"kind": "stationary", "position": [0.1, -0.2, 0.0]}
    scene = replace(load(SCENES / "default.yaml"), pulse_processor=processor,
                    motion=_motion(still), motion_spec=still, firmware=DATASET_BUILD,
                    card_stalls=False)  # every frame logged: the replay sees what the deck saw
    card = tmp_path / "card"
    card.mkdir()
    config = (SCENES / "config.txt").read_text() + "on:lhUartFrame\n"
    (card / "config.txt").write_text(config)
    cf = MockServer(scene, card=card).cf
    cf.set_param("lighthouse.method", 0)
    cf.usd.set_logging(1, cf.cf_us(cf.t))
    cf.advance(cf.t + 6.0)
    cf.usd.set_logging(0, cf.cf_us(cf.t))
    log = usdlog.load(sorted(card.glob("log[0-9][0-9]"))[-1])
    onboard = log["lhCrossingBeam"]
    assert len(log["lhUartFrame"]) > 4 * 2 * 2 * 50 * 5  # every sensor, sweep and station
    replayed = frames.replay_frames(log, SYSTEM, processor)
    assert len(onboard) > 20 and np.array_equal(replayed.t_ms, onboard.timestamp_ms)
    logged = np.stack([onboard["x"], onboard["y"], onboard["z"]], axis=-1)
    assert np.array_equal(replayed.position, logged)


@pytest.mark.dataset
@pytest.mark.parametrize("folder, processors", [("lh2_crossingBeam_jitter", (LH2_FIRMWARE, RELAXED)),
                                                ("lh1_crossingBeam_jitter", (LH1_FIRMWARE,))])
def test_the_mock_restaging_the_stationary_recordings_gives_their_figures(tmp_path, folder,
                                                                          processors):
    """Each stationary crossing-beam recording re-staged in the mock (its room, the pose its own
    log shows, the measured noise of its system) at the FPGA's frames, through the firmware's
    pulse processor (LH2's, LH1's): pooled, its figures against the real ones (the onboard estimates the
    firmware logged; for relaxed, the relaxed replay of the real frames): estimates per second
    within 20 %, the paper's frequency within 5 Hz (mean and std), jitter within 30 %."""
    from lhlink.estimate.pose import stationary_pose
    from lhlink.estimate.series import onboard
    from lhlink.mock.restage import record_standing
    paths = dataset_logs(folder)
    if not paths:
        pytest.skip(f"no {folder} in the dataset here")
    config = system_config.load(paths[0].parent / "system-config.yaml")
    system = LighthouseSystem.from_config(config)
    logs = [usdlog.load(path) for path in paths]
    for processor in processors:
        t, p = [], []
        for k, log in enumerate(logs):
            position, yaw = stationary_pose(log, system)
            span_s = (log["lhCrossingBeam"].timestamp_ms[-1] - log["lhCrossingBeam"].timestamp_ms[0]) / 1000
            mock_log = record_standing(config, position, yaw, span_s,
                                       tmp_path / f"card-{processor.name}-{k}", processor, k + 1)
            t.append(onboard(mock_log).t_ms)
            p.append(onboard(mock_log).position)
        mock = precision(t, p)
        real = _pooled(logs, system, processor if processor.relaxed else None)
        assert abs(mock.per_s - real.per_s) <= 0.2 * real.per_s, (processor.name, mock, real)
        if not processor.relaxed:
            assert abs(mock.freq_mean_hz - real.freq_mean_hz) <= 5, (mock, real)
            assert abs(mock.freq_std_hz - real.freq_std_hz) <= 5, (mock, real)
            assert abs(mock.jitter_mm - real.jitter_mm) <= 0.3 * real.jitter_mm, (mock, real)


@pytest.mark.dataset
def test_a_simulated_hand_held_lh1_recording_loses_sweep_partners_as_the_real_lh1_logs(tmp_path):
    """Lone sweeps (logged without their partner) in a minute of the mock swept by hand in the
    LH1 room, against the real LH1 crossing-beam flight and stationary logs pooled (the shared
    subset holds no LH1 hand-held file): within a factor of 2. Most real ones are a station's
    sweep missed by all four sensors at once, the measured sync loss of ``Noise.measured``."""
    from lhlink.estimate.crossing_beam_replay import lone_sweeps
    from lhlink.estimate.series import onboard
    from lhlink.mock.restage import record
    from lhlink.mock.scene import hand_held
    paths = dataset_logs("lh1_crossingBeam_flight") + dataset_logs("lh1_crossingBeam_jitter")
    if not paths:
        pytest.skip("no LH1 crossing-beam flight or stationary recordings in the dataset here")
    logs = [usdlog.load(path) for path in paths]
    real = np.concatenate([lone_sweeps(log) for log in logs]).mean()
    center = np.nanmean(onboard(logs[0]).position, axis=0)  # where the flight flew
    config = system_config.load(paths[0].parent / "system-config.yaml")
    simulated = record(hand_held(config, center, [0.5, 0.5, 0.3]), 60.0, tmp_path / "card")
    share = lone_sweeps(simulated).mean()
    assert real / 2 <= share <= 2 * real, (share, real)


@pytest.mark.dataset
def test_the_mocks_card_stalls_leave_the_gaps_of_the_real_logs(tmp_path):
    """The LH2 stationary recordings re-staged with the dataset's config.txt (its 2048-byte
    ring and the raw frames), the card stalling as ``CardStalls`` says: the ``fixedFrequency``
    gaps (where the ring filled and events were dropped), pooled, number within 50 % of the
    real logs' and none longer than the longest gap of any real log here (the dataset's cards'
    longest pause) by more than 25 ms; a card that never stalls leaves none."""
    from lhlink.estimate.pose import stationary_pose
    from lhlink.mock.restage import record
    from lhlink.mock.scene import standing
    from support import dataset_file
    paths = dataset_logs("lh2_crossingBeam_jitter")
    if not paths:
        pytest.skip("no lh2_crossingBeam_jitter in the dataset here")
    config = system_config.load(paths[0].parent / "system-config.yaml")
    card_config = dataset_file("config.txt").read_text()

    def gaps(log):
        dt = np.diff(log["fixedFrequency"].timestamp_ms)
        return dt[dt > 15]

    real, mock = [], []
    for k, path in enumerate(paths):
        log = usdlog.load(path)
        position, yaw = stationary_pose(log, LighthouseSystem.from_config(config))
        span_s = (log["fixedFrequency"].timestamp_ms[-1] - log["fixedFrequency"].timestamp_ms[0]) / 1000
        scene = standing(config, position, yaw, LH2_FIRMWARE, k + 1)
        mock.append(gaps(record(scene, span_s, tmp_path / f"c{k}", card_config)))
        real.append(gaps(log))
        if k == 0:
            steady = replace(scene, card_stalls=False)
            assert len(gaps(record(steady, span_s, tmp_path / "steady", card_config))) == 0
    real, mock = np.concatenate(real), np.concatenate(mock)
    assert abs(len(mock) - len(real)) <= 0.5 * len(real), (mock, real)
    longest = max(gaps(usdlog.load(path)).max(initial=0) for path in dataset_logs())
    assert mock.max() <= longest + 25, (mock, longest)


def _sweep_frame_gaps_ms(log):
    """The logged times between consecutive frames of one sweep (FPGA stamps under 2000 ticks
    apart): how fast the deck's UART brought them to the pulse processor."""
    e = log["lhUartFrame"]
    ticks = np.diff(e["timestampFPGA"].astype(np.int64)) & frames.MASK
    return np.diff(e.timestamp_ms)[ticks < 2000]


@pytest.mark.dataset
def test_the_mocks_frames_cross_the_uart_as_the_real_ones(tmp_path):
    """An LH2 Crazyflie standing in the dataset's LH2 room with the dataset's config.txt: the
    frames of one sweep, which the FPGA saw within 20 us, are logged about 0.52 ms apart (the
    UART's 12 bytes at 230400 baud): the median gap within 15 % of the real logs'."""
    from support import dataset_file
    from lhlink.mock.restage import record
    from lhlink.mock.scene import standing
    paths = dataset_logs("lh2_crossingBeam_jitter")
    if not paths:
        pytest.skip("no lh2_crossingBeam_jitter in the dataset here")
    real = np.median(np.concatenate([_sweep_frame_gaps_ms(usdlog.load(p)) for p in paths]))
    config = system_config.load(paths[0].parent / "system-config.yaml")
    mock = record(standing(config, [0.0, 0.0, 0.0]), 3.0, tmp_path / "card",
                  dataset_file("config.txt").read_text())
    assert abs(np.median(_sweep_frame_gaps_ms(mock)) - real) <= 0.15 * real, real
