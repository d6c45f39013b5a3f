"""Reference figures of the paper's dataset, per file, as its README gives them.

Every figure here was computed by the dataset authors' published analysis
scripts (the paper's Section IV method; ``compute_jitter.readData`` for
precision, the 5 ms offset grid for accuracy), never by lhlink. They are per
file so that a test holds on whichever files of the dataset are present: the
shared subset or a full clone, where the same names are the same recordings.
Folder aggregates are pooled from the files present with :func:`pool`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Precision:
    """One file's estimates (or mocap frames) over the whole log: eq. (15) and 1/dt."""

    n: int  # position differences
    freq_mean_hz: float
    freq_std_hz: float
    jitter_mm: float


PRECISION = {  # README, "Per file, by the same published method"
    "lh1_crossingBeam_jitter/log00": Precision(446, 30.2879, 1.0049, 0.4100),
    "lh1_crossingBeam_jitter/log01": Precision(384, 28.9212, 5.3505, 0.6938),
    "lh1_crossingBeam_jitter/log02": Precision(448, 30.3312, 0.1702, 0.4506),
    "lh1_crossingBeam_jitter/mocap00.npy": Precision(3594, 300.0000, 0.0424, 0.1409),
    "lh1_crossingBeam_jitter/mocap01.npy": Precision(3594, 300.0000, 0.0424, 0.0435),
    "lh1_crossingBeam_jitter/mocap02.npy": Precision(3594, 300.0000, 0.0424, 0.0532),
    "lh1_kalman_jitter/log00": Precision(1487, 101.0665, 3.4790, 0.2467),
    "lh1_kalman_jitter/log01": Precision(1489, 101.0684, 3.3966, 5.4547),
    "lh1_kalman_jitter/log02": Precision(1490, 101.1026, 3.1378, 2.4363),
    "lh1_kalman_jitter/mocap00.npy": Precision(3594, 300.0000, 0.0424, 0.0802),
    "lh1_kalman_jitter/mocap01.npy": Precision(3592, 300.0000, 0.0424, 0.0881),
    "lh1_kalman_jitter/mocap02.npy": Precision(3594, 300.0000, 0.0424, 0.0848),
    "lh2_crossingBeam_jitter/log00": Precision(213, 29.5591, 17.8411, 0.2499),
    "lh2_crossingBeam_jitter/log01": Precision(443, 42.9986, 13.4708, 0.2135),
    "lh2_crossingBeam_jitter/log02": Precision(168, 25.6556, 18.0453, 0.2638),
    "lh2_crossingBeam_jitter/mocap00.npy": Precision(3594, 300.0000, 0.0424, 0.0456),
    "lh2_crossingBeam_jitter/mocap01.npy": Precision(3594, 300.0000, 0.0424, 0.0483),
    "lh2_crossingBeam_jitter/mocap02.npy": Precision(3594, 300.0000, 0.0424, 0.0388),
    "lh2_kalman_jitter/log00": Precision(1487, 101.0508, 3.7369, 0.2656),
    "lh2_kalman_jitter/log01": Precision(1486, 101.0516, 3.7047, 0.6989),
    "lh2_kalman_jitter/log02": Precision(1492, 101.0713, 3.2952, 0.9323),
    "lh2_kalman_jitter/mocap00.npy": Precision(3594, 300.0000, 0.0424, 0.0555),
    "lh2_kalman_jitter/mocap01.npy": Precision(3594, 300.0000, 0.0424, 0.0321),
    "lh2_kalman_jitter/mocap02.npy": Precision(3594, 300.0000, 0.0424, 0.0411),
}

POOLED = {  # README, Table III for the subset: (freq mean, freq std, jitter, samples, mocap jitter)
    "lh1_crossingBeam_jitter": (29.89, 3.06, 0.524, 1278, 0.091),
    "lh1_kalman_jitter": (101.08, 3.34, 3.453, 4466, 0.084),
    "lh2_crossingBeam_jitter": (35.99, 17.47, 0.234, 824, 0.044),
    "lh2_kalman_jitter": (101.06, 3.58, 0.690, 4465, 0.044),
}
"""The subset's pooled rows; :func:`pool` over the per-file rows must give them back."""


@dataclass(frozen=True)
class Accuracy:
    """Eq. (16) after alignment with the published 5 ms grid (offsets each in -100..95 ms)."""

    points: int
    mean_m: float
    median_m: float
    p95_m: float
    max_m: float
    offsets_ms: tuple[float, float]


ACCURACY = {  # README, "Accuracy (eq. 16) after spatiotemporal alignment"
    "lh2_crossingBeam_move/log00": Accuracy(600, 0.0270, 0.0261, 0.0516, 0.0718, (15, 15)),
    "lh2_crossingBeam_move/log01": Accuracy(633, 0.0238, 0.0226, 0.0437, 0.0575, (15, 20)),
    "lh1_crossingBeam_flight/log00": Accuracy(1524, 0.0158, 0.0165, 0.0300, 0.0352, (20, 15)),
    "lh2_crossingBeam_flight/log01": Accuracy(712, 0.0129, 0.0112, 0.0244, 0.0278, (15, 10)),
    "lh2_kalman_flight/log01": Accuracy(4078, 0.0136, 0.0133, 0.0250, 0.0662, (15, 5)),
}


def pool(rows: list[Precision]) -> Precision:
    """The README's pooling of per-file figures: N = sum n_i, weighted means of m_i and of
    s_i^2 + m_i^2 (so the pooled std), and the RMS of the jitters weighted by n_i."""
    n = sum(r.n for r in rows)
    mean = sum(r.n * r.freq_mean_hz for r in rows) / n
    second = sum(r.n * (r.freq_std_hz ** 2 + r.freq_mean_hz ** 2) for r in rows) / n
    jitter = math.sqrt(sum(r.n * r.jitter_mm ** 2 for r in rows) / n)
    return Precision(n, mean, math.sqrt(max(second - mean ** 2, 0.0)), jitter)


def folder_of(key: str) -> str:
    return key.split("/")[0]
