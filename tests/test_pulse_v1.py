"""The LH1 pulse processor (the dataset firmware's pulse_processor_v1.c) on synthetic frames
with known angles, and the mock's LH1 deck at the frame level against the real LH1 logs."""
from __future__ import annotations

import numpy as np
import pytest

from support import dataset_logs
from lhlink.estimate.pulse_v1 import FRAME_LENGTH, PulseProcessorV1, _code, sync_width
from lhlink.estimate.registry import LH1_FIRMWARE
from lhlink.mock.decks import fpga_lh1
from lhlink.protocol import system_config, usdlog

MASK = (1 << 24) - 1
TURN_TICKS = 2 * FRAME_LENGTH  # one station's two periods


def _run(angles, turns, first_tick=0, lost=(), seed=0):
    """Frames of ``turns`` station turns (master, slave, master, ...) with ``angles[station]``
    ``(sensor, 2)``; ``lost``: (turn, axis, station) flashes nobody sees. Returns the processor's
    sweeps as (turn they came in, station, axis, angles)."""
    rng = np.random.default_rng(seed)
    v1, out = PulseProcessorV1(), []
    for turn in range(turns):
        role = turn % 2
        seen = np.ones((2, 2, 4), bool)
        for t, axis, station in lost:
            if t == turn:
                seen[axis, station] = False
        for pulse in fpga_lh1.station_turn(first_tick + turn * TURN_TICKS, role, 2, angles[role],
                                           seen, rng):
            sweep = v1.feed(pulse.sensor, pulse.tick & MASK, pulse.width)
            if sweep is not None:
                out.append((turn, sweep.station, sweep.axis, sweep.angles))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_the_lh1_pulse_processor_gives_back_the_angles_the_frames_were_made_from(seed):
    """Random angles (within a station's +-60 degrees), timestamps that wrap the FPGA's 24 bits:
    once synchronised, every sweep of both stations and axes comes out, each sensor's angle within
    two ticks (2 pi / 400000 each): the hit's rounding and the flash's spread over its sensors."""
    rng = np.random.default_rng(seed)
    angles = [rng.uniform(-1.0, 1.0, (4, 2)).astype(np.float32) for _ in range(2)]
    first = int(rng.integers(0, 1 << 24))  # the wrap falls somewhere in the ~40 turns
    out = _run(angles, 40, first_tick=first, seed=seed)
    assert out, "never synchronised"
    assert out[0][0] <= 4  # synchronised within a few turns (8 pulses per sensor)
    for _, station, axis, got in out:
        assert sorted(got) == [0, 1, 2, 3]
        for sensor, angle in got.items():
            assert abs(angle - angles[station][sensor, axis]) < 2 * 2 * np.pi / 400000
    # after synchronising nothing is lost: each turn's flashes close two sweeps
    steady = [o for o in out if o[0] >= out[0][0] + 2]
    assert len(steady) == 2 * (40 - out[0][0] - 2)


def test_a_flash_width_carries_its_axis_and_skip_bits():
    for axis in (0, 1):
        for skip in (False, True):
            for data in (0, 1):
                assert _code(sync_width(axis, skip, data)) == axis | data << 1 | skip << 2


@pytest.mark.parametrize("lost_station", [0, 1])
@pytest.mark.parametrize("lost_axis", [0, 1])
@pytest.mark.parametrize("sweeping", [True, False])
def test_a_lost_flash_costs_its_station_one_sweep_and_at_most_the_next(lost_station, lost_axis,
                                                                      sweeping):
    """A flash no sensor saw: the firmware loses that station's sweep of that axis, in the
    period of the flash when the station sweeps then, or two periods later (its next flash of
    that axis measures a frame width of two periods, out of range). A sweep rejected for its
    frame width keeps its hits stored (``processPreviousFrame`` returns before clearing them),
    so they may block the sweep right after it too; nothing else is lost."""
    angles = [np.full((4, 2), 0.1, np.float32), np.full((4, 2), -0.2, np.float32)]
    turn = 10 + (lost_station if sweeping else 1 - lost_station)  # the master sweeps in even turns
    full = [o[:3] for o in _run(angles, 20)]
    cut = [o[:3] for o in _run(angles, 20, lost=[(turn, lost_axis, lost_station)])]
    missing = [o for o in full if o not in cut]
    assert cut == [o for o in full if o not in missing]
    assert 1 <= len(missing) <= 2 and missing[0][1:] == (lost_station, lost_axis), missing
    first = full.index(missing[0])
    period = 2 * turn + lost_axis + (0 if sweeping else 2)  # the lost sweep's, counted in
    assert missing[0][0] == (period + 1) // 2                # turns: the next flash closes it
    assert missing[1:] in ([], [full[first + 1]])


def _flash_and_sweep_frames(log):
    """Per 1/120 s period of a log's lhUartFrame events: flash frames (hits within 50 ticks of
    each other, or 10000 ticks from another group) and sweep frames."""
    e = log["lhUartFrame"]
    step = np.diff(e["timestampFPGA"].astype(np.int64)) & MASK
    step[step > MASK // 2] -= MASK + 1
    ticks = np.sort(np.concatenate([[0], np.cumsum(step)]))
    group = np.concatenate([[0], np.cumsum(np.diff(ticks) > 50)])
    starts = ticks[np.r_[0, np.flatnonzero(np.diff(group)) + 1]]
    gap_after, gap_before = np.r_[np.diff(starts), 1e9], np.r_[1e9, np.diff(starts)]
    flash = (abs(gap_after - 10000) < 600) | (abs(gap_before - 10000) < 600)
    periods = (ticks[-1] - ticks[0]) / FRAME_LENGTH
    return np.isin(group, np.flatnonzero(flash)).sum() / periods, (~flash).sum() / periods


@pytest.mark.dataset
def test_the_mocks_lh1_frames_are_logged_as_the_real_lh1_logs_hold_them(tmp_path):
    """An LH1 Crazyflie standing in the dataset's LH1 room, the dataset's config.txt (raw frames
    on): per period, one sweep frame (the first sensor's hit) as in the real LH1 logs, and the
    flash frames within 15 % of the real logs' pooled share."""
    from support import dataset_file
    from lhlink.mock.restage import record
    from lhlink.mock.scene import standing
    paths = dataset_logs("lh1_kalman_jitter") + dataset_logs("lh1_crossingBeam_flight")
    logs = [log for log in map(usdlog.load, paths) if "lhUartFrame" in log]
    if not logs:
        pytest.skip("no LH1 recording with raw frames (lhUartFrame) in the dataset here")
    real = np.array([_flash_and_sweep_frames(log) for log in logs])
    config = system_config.load(paths[0].parent / "system-config.yaml")
    scene = standing(config, [0.3, 0.7, 0.76], 2.5, LH1_FIRMWARE)
    mock = _flash_and_sweep_frames(record(scene, 5.0, tmp_path / "card",
                                          dataset_file("config.txt").read_text()))
    assert np.all(abs(real[:, 1] - 1) < 0.2) and abs(mock[1] - 1) < 0.05, (real, mock)
    assert abs(mock[0] - real[:, 0].mean()) <= 0.15 * real[:, 0].mean(), (real, mock)


def test_an_lh1_mock_refuses_an_lh2_pulse_processor_in_one_line(tmp_path, capsys):
    from lhlink.cli.main import main
    from lhlink.mock.scene import SCENES
    config = tmp_path / "lh1.yaml"
    config.write_text((SCENES / "default-system-config.yaml").read_text()
                      .replace("systemType: 2", "systemType: 1"))
    scene = tmp_path / "scene.yaml"
    scene.write_text(f"system_config: {config}\n")
    assert main(["mock", "--scene", str(scene), "--pulse-processor", "relaxed", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lhlink mock: pulse processor 'relaxed': LH2 only (an LH1 deck runs the "
                   "firmware's)"]
