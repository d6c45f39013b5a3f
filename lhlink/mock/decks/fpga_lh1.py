"""The Lighthouse deck's FPGA in an LH1 room: one frame per pulse a sensor sees.

Every 1/120 s the master station flashes, the slave 10000 ticks later, then
one rotor sweeps: the master's first axis, its second, the slave's first, its
second, over and over (the dataset's LH1 logs show this order: the sensor its
sweep frames name is the first one each sweep reaches). The flash's width
says which axis sweeps and which station skips (``pulse_v1.sync_width``); a
sweep hit is short (10 us here) and comes ``period/4 + angle * period / 2pi``
ticks after its station's flash, the period being the 400000 ticks between
two of a station's flashes of one axis. Each frame then crosses the UART
(``lighthouse.UART_FRAME_US``), so a flash seen by four sensors reaches the
pulse processor over 2 ms, as the dataset's logged times show.

What the dataset's firmware logged of these frames (``lhUartFrame``, measured
on lh1_kalman_jitter and lh1_crossingBeam_flight: 1040 of the 1440 frames a
second) is not all of them, and the firmware that logged them is not
published: each flash hit appears with probability 0.88 (0.65-0.94 per file;
the sensors' angles show the pulse processor had them all), and of a sweep
only the first sensor's hit. The mock logs the same share.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...estimate.pulse_v1 import FRAME_LENGTH, SYNC_SEPARATION, sync_width

AXIS_TICKS = 2 * FRAME_LENGTH  # between two flashes of one station and axis
SWEEP_WIDTH = 240
LOGGED_FLASH_HIT = 0.88


@dataclass
class Pulse:
    tick: int  # the FPGA's clock (24 MHz, unwrapped)
    sensor: int
    width: int
    logged: bool  # what the dataset's firmware would have logged as lhUartFrame


def station_turn(first_tick: int, role: int, n_stations: int, angles: np.ndarray,
                 flash_seen: np.ndarray, rng: np.random.Generator, axes=(0, 1)) -> list[Pulse]:
    """The pulses of the two periods in which one station sweeps (its first axis, then its
    second; or those of ``axes``), from ``first_tick``: ``role`` 0 for the master, 1 for the
    slave; ``angles`` ``(sensor, 2)`` its sweep angles at the sensors (NaN: not hit);
    ``flash_seen`` ``(period, station, sensor)`` which sensors see each flash (a lost flash:
    none)."""
    pulses = []
    for axis in axes:
        period = first_tick + axis * FRAME_LENGTH
        for station in range(n_stations):
            width = sync_width(axis, skip=station != role)
            at = period + station * SYNC_SEPARATION
            for sensor in np.flatnonzero(flash_seen[axis, station]):
                pulses.append(Pulse(at + int(rng.integers(0, 2)), int(sensor), width,
                                    bool(rng.random() < LOGGED_FLASH_HIT)))
        flash = period + role * SYNC_SEPARATION
        hit = np.isfinite(angles[:, axis])
        ticks = flash + AXIS_TICKS / 4 + angles[hit, axis].astype(np.float64) * AXIS_TICKS / (2 * np.pi)
        order = np.argsort(ticks)
        for k, (tick, sensor) in enumerate(zip(ticks[order], np.flatnonzero(hit)[order])):
            pulses.append(Pulse(int(round(tick)), int(sensor), SWEEP_WIDTH, k == 0))
    pulses.sort(key=lambda p: p.tick)
    return pulses
