"""The mock's Lighthouse deck at the FPGA's frame level against the real deck.

Each stationary crossing-beam recording of the dataset (LH2 and LH1) is
re-staged in the mock: its
room (system-config.yaml), where and which way the Crazyflie stood
(:func:`lhlink.estimate.pose.stationary_pose` on its own log), the measured
sweep noise of its system (``Noise.measured``, fitted on these same files), as
long as it recorded. The mock's log, and the real one,
analysed alike: estimates per second, the paper's frequency (mean ± std of
1/dt) and jitter, per file and pooled; the real figures are the firmware's own
logged estimates (for ``relaxed``: the relaxed replay of the real frames), the
mock's ideal sweeps the baseline the frame level replaces.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from _common import dataset_root, results

from lhlink.analysis.core.metrics import precision
from lhlink.estimate import registry
from lhlink.estimate.crossing_beam_replay import lone_sweeps
from lhlink.estimate.frames import replay_frames
from lhlink.estimate.pose import stationary_pose
from lhlink.estimate.system import LighthouseSystem
from lhlink.estimate.series import onboard
from lhlink.mock.restage import record_standing
from lhlink.protocol import recording, system_config, usdlog


def _cb(log):
    series = onboard(log)
    return series.t_ms, series.position


def row(name, t, p, logs) -> str:
    pr = precision(t, p)
    lone = np.concatenate([lone_sweeps(log) for log in logs])
    return (f"  {name:<34}{pr.per_s:>7.1f}{pr.freq_mean_hz:>8.1f} ± {pr.freq_std_hz:<5.1f}"
            f"{pr.jitter_mm:>10.3f}{100 * lone.mean():>9.2f}")


def main() -> None:
    ideal, firmware, relaxed = registry.IDEAL, registry.LH2_FIRMWARE, registry.RELAXED
    for name, processors in (("lh2_crossingBeam_jitter", (ideal, firmware, relaxed)),
                             ("lh1_crossingBeam_jitter", (ideal, registry.LH1_FIRMWARE))):
        folder = dataset_root() / name
        if folder.is_dir():
            print(f"\n{name}{'':<16}{'per s':>5}{'1/dt [Hz]':>14}{'jitter [mm]':>12}{'lone [%]':>9}")
            compare(folder, processors)


def compare(folder: Path, processors) -> None:
    config = system_config.load(folder / recording.SYSTEM_CONFIG)
    system = LighthouseSystem.from_config(config)
    logs = [usdlog.load(p) for p in recording.logs(folder)]
    with tempfile.TemporaryDirectory() as tmp:
        for processor in processors:
            real_t, real_p, mock_t, mock_p, mock_logs = [], [], [], [], []
            for k, log in enumerate(logs):
                position, yaw = stationary_pose(log, system)
                t, p = _cb(log)
                if processor.relaxed:  # the real frames through it, too
                    e = replay_frames(log, system, processor)
                    t, p = e.t_ms, e.position.astype(np.float64)
                real_t.append(t)
                real_p.append(p)
                m = record_standing(config, position, yaw, (t[-1] - t[0]) / 1000,
                                    Path(tmp) / f"{processor.name}-{k}", processor, k + 1)
                mt, mp = _cb(m)
                mock_logs.append(m)
                mock_t.append(mt)
                mock_p.append(mp)
                print(f"  log {k} at {np.round(position, 3)}, yaw {yaw:.1f} deg")
                replayed = f" ({processor.name} replay)" if processor.relaxed else ""
                print(row("    real" + replayed, [t], [p], [log]))
                print(row(f"    mock ({_deck(processor)})", [mt], [mp], [m]))
            replayed = f" ({processor.name})" if processor.relaxed else ""
            print(row(f"pooled real{replayed}", real_t, real_p, logs))
            print(row(f"pooled mock ({_deck(processor)})", mock_t, mock_p, mock_logs))


def _deck(processor) -> str:
    return processor.name if processor.frames else "ideal sweeps"


if __name__ == "__main__":
    with results("mock-fidelity"):
        main()
