"""The mock's uSD card stalls against the dataset's: the ``fixedFrequency`` gaps they leave.

Each LH2 stationary crossing-beam recording is re-staged in the mock as
``bench/mock_fidelity.py`` does (its room, pose and yaw, the measured noise,
as long as it recorded), the card stalling as ``CardStalls`` says, twice: with
the dataset's ``config.txt`` (a 2048-byte ring and the raw frames: the ring
fills during a stall and the deck drops events, as the real one did) and with
the packaged ``config.txt`` (4096 bytes, no raw frames). A gap is a step of
more than 15 ms between ``fixedFrequency`` events (100 Hz when nothing is lost).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from _common import dataset_root, results

from lhlink.estimate.pose import stationary_pose
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.restage import record
from lhlink.mock.scene import SCENES, standing
from lhlink.protocol import recording, system_config, usdlog

GAP_MS = 15


def gaps(log) -> np.ndarray:
    dt = np.diff(log["fixedFrequency"].timestamp_ms)
    return dt[dt > GAP_MS]


def describe(name: str, found: list[np.ndarray]) -> str:
    pooled = np.concatenate(found)
    spread = f" of {pooled.min():.0f}-{pooled.max():.0f} ms" if len(pooled) else ""
    return (f"  {name:<44}{len(pooled):>3} gaps{spread:<16} per file "
            + " ".join(str(len(g)) for g in found))


def main() -> None:
    data = dataset_root()
    folder = data / "lh2_crossingBeam_jitter"
    card_config = next((p / "config.txt" for p in (data, data.parent) if (p / "config.txt").is_file()),
                       None)
    if not folder.is_dir() or card_config is None:
        raise SystemExit("needs lh2_crossingBeam_jitter and the dataset's config.txt")
    config = system_config.load(folder / recording.SYSTEM_CONFIG)
    system = LighthouseSystem.from_config(config)
    real, dataset_card, packaged_card = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k, path in enumerate(recording.logs(folder)):
            log = usdlog.load(path)
            position, yaw = stationary_pose(log, system)
            t = log["fixedFrequency"].timestamp_ms
            scene = standing(config, position, yaw, "firmware", k + 1)
            real.append(gaps(log))
            dataset_card.append(gaps(record(scene, (t[-1] - t[0]) / 1000, Path(tmp) / f"d{k}",
                                            card_config.read_text())))
            packaged_card.append(gaps(record(scene, (t[-1] - t[0]) / 1000, Path(tmp) / f"p{k}",
                                             (SCENES / "config.txt").read_text())))
    print(f"{folder.name}: fixedFrequency gaps over {GAP_MS} ms")
    print(describe("real deck", real))
    print(describe("mock, the dataset's config.txt", dataset_card))
    print(describe("mock, the packaged config.txt", packaged_card))


if __name__ == "__main__":
    with results("card-stalls"):
        main()
