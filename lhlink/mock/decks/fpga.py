"""The Lighthouse deck's FPGA, as the firmware sees it: one frame per sensor hit (LH2; LH1:
``fpga_lh1``).

A station's rotor sweeps two light planes per revolution; each sensor hit is
reported as a frame with the FPGA's 24 MHz timestamp (24 bits), the sensor,
the channel where the beam word decoded and, on some frames, the beam-word
offset (the rotor's position, in 6 MHz units, so a multiple of 4 ticks). What
the FPGA loses and decodes is taken from the dataset's LH2 stationary logs
(lh2_crossingBeam_jitter, 7508 groups of four frames):

- a hit due close after the previous one (another sensor's, the same sweep)
  may be lost. Not simply when too close: the stationary logs, where each
  sweep's sensor gaps stay put, lose the later of two hits 7 ticks apart in
  0.6 % of sweeps, 19 ticks apart in 65 %, 33 apart in 27 %, and none further
  than 60 apart; the chance here follows those points (linear between them);
- the first frame of a sweep never carries a decoded channel (the FPGA needs a
  second sensor's bits), each later one does with probability 0.917;
- the second frame carries the offset in 99.6 % of sweeps, the fourth one too
  in 8.5 % (which the firmware then rejects: its main loss).
"""
from __future__ import annotations

import math

import numpy as np

from ...estimate.frames import CYCLE_PERIODS, MASK, NO_CHANNEL, TICKS_PER_US, Frame

DROP_CURVE = ((0, 0.0), (7, 0.006), (19, 0.65), (33, 0.27), (60, 0.0))  # gap, ticks -> P(lost)
CHANNEL_DECODED = 0.917
OFFSET_ON_SECOND = 0.996
OFFSET_ON_FOURTH = 0.085
OFFSET_UNIT = 4  # the offset is counted at 6 MHz


def sweep_offsets(angles: np.ndarray, channel: int) -> np.ndarray:
    """Ticks after the rotor's zero when each sensor is hit, per sweep ``(sensor, 2)``: the
    inverse of the pulse processor's angle formula."""
    period = CYCLE_PERIODS[channel]
    shift = np.array([np.pi - np.pi / 3, np.pi + np.pi / 3])
    return (np.asarray(angles, np.float64) + shift) * period / (2 * np.pi)


def drop_chance(gap: float) -> float:
    """:data:`DROP_CURVE` at ``gap`` ticks, computed as ``np.interp`` computes it (the same
    double, without numpy's cost for one value)."""
    xs, ys = DROP_X, DROP_Y
    if gap > xs[-1]:
        return ys[-1]
    if gap < xs[0]:
        return ys[0]
    j = 0
    while j + 1 < len(xs) and xs[j + 1] <= gap:
        j += 1
    if j == len(xs) - 1 or xs[j] == gap:
        return ys[j]
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    return slope * (gap - xs[j]) + ys[j]


DROP_X = tuple(float(x) for x, _ in DROP_CURVE)
DROP_Y = tuple(float(y) for _, y in DROP_CURVE)


def revolution_frames(angles: np.ndarray, channel: int, zero_tick: int, zero_us: float,
                      rng: np.random.Generator, sweeps=(0, 1)) -> list[Frame]:
    """The frames of one revolution of ``channel``'s rotor (of its ``sweeps``): ``angles``
    ``(sensor, 2)`` are the sweep angles at the sensors (NaN: not hit), the rotor at zero at
    ``zero_tick`` (the FPGA's clock, unwrapped) and ``zero_us`` (the Crazyflie's).

    Each hit after a sweep's first draws whether it is lost; each kept frame after the first
    whether its channel decoded, the second and fourth whether they carry the offset: the
    same draws, in the same order, as one call per kind (the generator's stream is the same
    whether drawn one at a time or in a batch)."""
    frames = []
    offsets = sweep_offsets(angles, channel).tolist()
    for sweep in sweeps:
        hits = sorted((row[sweep], s) for s, row in enumerate(offsets) if math.isfinite(row[sweep]))
        lost = rng.random(len(hits) - 1).tolist() if len(hits) > 1 else []
        kept = hits[:1]
        for (offset, sensor), u in zip(hits[1:], lost):
            if u < drop_chance(offset - kept[-1][0]):
                continue  # lost behind the previous hit
            kept.append((offset, sensor))
        n = len(kept)
        draws = iter(rng.random(n - 1 + (n > 1) + (n > 3)).tolist() if n > 1 else ())
        for k, (offset, sensor) in enumerate(kept):
            decoded = k > 0 and next(draws) < CHANNEL_DECODED
            carries = (k == 1 and next(draws) < OFFSET_ON_SECOND) or \
                (k == 3 and next(draws) < OFFSET_ON_FOURTH)
            ticks = int(round(zero_tick + offset))
            reported = int(round(offset / OFFSET_UNIT)) * OFFSET_UNIT if carries else 0
            frames.append(Frame(sensor, channel if decoded else None, reported, ticks & MASK,
                                int(round(zero_us + offset / TICKS_PER_US))))
    return frames


def uart_payload(frame: Frame) -> tuple:
    """The ``lhUartFrame`` event of a frame, as the dataset's firmware logged it."""
    channel = NO_CHANNEL if frame.channel is None else frame.channel
    return (frame.sensor, channel, frame.offset, frame.ts, frame.ts + (1 << 28))
