"""The dataset (2021) firmware's LH1 pulse processor, rule for rule (``pulse_processor_v1.c``).

An LH1 room works in periods of 1/120 s (200000 ticks of the deck's 24 MHz
clock): the master station (0) flashes, the slave (1) flashes 10000 ticks
later, then one rotor of one station sweeps the room. The flash's width says
which axis sweeps, whether its station skips this period and one bit of its
calibration data (OOTX). A sweep hit (width under 512 ticks) becomes an angle
from its delay after the sweeping station's flash, against that station's
and axis's frame width (the ticks between two of its flashes of that axis,
about 400000: a value outside 395000-405000 rejects the sweep). The processor
first synchronises: it keeps every sensor's last 8 pulses and looks for two
master flashes one period apart; a flash where none is due, or a slave's
before two stations were seen, starts it over.

The mock's Lighthouse deck runs it on the frames it simulates for LH1
(:mod:`lhlink.mock.decks.fpga_lh1`), so a lost flash costs the sweeps the
firmware loses with it. The frames the dataset logs (``lhUartFrame``) cannot
be replayed through it: they hold only the first sensor's hit of each sweep.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constants import N_SENSORS

FRAME_LENGTH = 200000
SWEEP_MAX_WIDTH = 512
SYNC_DIVIDER = 250
SYNC_BASE_WIDTH = 1250 + SYNC_DIVIDER // 2
SYNC_MIN_WIDTH = 1250 - SYNC_DIVIDER
SYNC_MAX_WIDTH = 1250 + SYNC_DIVIDER * 8
SYNC_SEPARATION = 10000
SYNC_MIN_SEPARATION = SYNC_SEPARATION - 2500
SYNC_MAX_SEPARATION = SYNC_SEPARATION + 2500
SENSOR_MAX_DISPERSION = 10
MAX_FRAME_LENGTH_NOISE = 400
FRAME_WIDTH_MIN, FRAME_WIDTH_MAX = 395000, 405000
HISTORY_LENGTH = 8
TS_BITS = 24
TS_MAX = (1 << TS_BITS) - 1


def ts_diff(a: int, b: int) -> int:
    return (a - b) & TS_MAX


def _code(width: int) -> int:
    """The flash's three bits: C's truncating division of ``(width - base) / divider``."""
    return int((width - SYNC_BASE_WIDTH) / SYNC_DIVIDER)


def sync_width(axis: int, skip: bool, data: int = 0) -> int:
    """A flash's width for these bits (62.5 us plus 10.4 us per code step), as the firmware
    reads it back."""
    return SYNC_BASE_WIDTH + 125 + SYNC_DIVIDER * (axis | (data << 1) | (int(skip) << 2))


@dataclass
class Sweep:
    """One station's sweep of one axis: the angle (float32, as onboard) per sensor that saw it."""

    station: int
    axis: int
    angles: dict


@dataclass
class PulseProcessorV1:
    synchronized: bool = False
    stations_synchronized: int = 0
    # per sensor its last pulses (ts, width); as onboard, a restart rewinds the index only, so a
    # sensor's older pulses still fill the slots its new ones have not reached
    history: list = field(default_factory=lambda: [[(0, 0)] * HISTORY_LENGTH for _ in range(N_SENSORS)])
    history_idx: list = field(default_factory=lambda: [0] * N_SENSORS)
    sync0_times: list = field(default_factory=lambda: [0] * N_SENSORS)  # static onboard too
    current_sync0: int = 0
    last_sync: int = 0
    current_sync: int = 0
    sync0_width: int = 0
    sync1_width: int = 0
    sync_x: list = field(default_factory=lambda: [0, 0])  # per station, its last axis-0 flash
    sync_y: list = field(default_factory=lambda: [0, 0])
    frame_width: list = field(default_factory=lambda: [[0, 0], [0, 0]])
    station: int = 0
    axis: int = 0
    sweeps: dict = field(default_factory=dict)  # sensor -> timestamp, or None: two hits (error)
    stored: bool = False

    def feed(self, sensor: int, ts: int, width: int) -> Sweep | None:
        """One frame (``pulseProcessorV1ProcessPulse``); the previous period's sweep when this
        frame is the flash that closes it."""
        if not self.synchronized:
            self._synchronize(sensor, ts, width)
            return None
        if self._is_sweep(ts, width):
            self.sweeps[sensor] = ts if sensor not in self.sweeps else None
            self.stored = True
            return None
        return self._process_sync(ts, width)

    # synchronisation
    def _synchronize(self, sensor: int, ts: int, width: int) -> None:
        self.history[sensor][self.history_idx[sensor]] = (ts, width)
        self.history_idx[sensor] += 1
        if self.history_idx[sensor] < HISTORY_LENGTH:
            return
        count = 0
        for pulses in self.history:
            found, t0 = _find_sync_time(pulses)
            if found:
                self.sync0_times[count] = t0
            if found >= self.stations_synchronized:  # as onboard, a sensor that found none
                self.stations_synchronized = found   # counts while no station is known, with
                count += 1                           # the time its slot held before
            system = _system_sync_time(self.sync0_times[:count])
            if system is not None:
                self.synchronized = True
                self.current_sync0 = self.last_sync = system
                break
        self.history_idx = [0] * N_SENSORS

    def _is_sweep(self, ts: int, width: int) -> bool:
        delta = ts_diff(ts, self.last_sync)
        return (SYNC_MAX_SEPARATION < delta < FRAME_LENGTH - 2 * SYNC_MAX_SEPARATION) or \
            width < SWEEP_MAX_WIDTH

    def _modulo(self, ts: int) -> int:
        m = ts_diff(ts, self.current_sync0) % FRAME_LENGTH
        return m - FRAME_LENGTH if m > FRAME_LENGTH // 2 else m

    # a flash
    def _process_sync(self, ts: int, width: int) -> Sweep | None:
        d = ts_diff(ts, self.last_sync)
        if not (SENSOR_MAX_DISPERSION < d < (1 << TS_BITS) - SENSOR_MAX_DISPERSION):
            return None  # another sensor's hit of the same flash
        m = self._modulo(ts)
        if not (-MAX_FRAME_LENGTH_NOISE < m < SYNC_MAX_SEPARATION):
            self._reset()  # a flash where none is due
            return None
        result = self._previous_frame()
        station = 1 if m > SYNC_SEPARATION // 2 else 0
        if station == 1 and self.stations_synchronized < 2:
            self._reset()
        else:
            self._store_sync(station, ts, width)
        return result

    def _previous_frame(self) -> Sweep | None:
        if not self.stored:
            return None
        angles = {}
        for sensor, ts in self.sweeps.items():
            if ts is None:
                continue
            delta = ts_diff(ts, self.current_sync)
            if delta < FRAME_LENGTH:
                width = self.frame_width[self.station][self.axis]
                if not FRAME_WIDTH_MIN <= width <= FRAME_WIDTH_MAX:
                    return None  # as onboard: the stored hits stay
                fw = np.float32(width)
                angles[sensor] = (np.float32(delta) - fw / np.float32(4)) * np.float32(2 * np.pi) / fw
        self.sweeps, self.stored = {}, False
        return Sweep(self.station, self.axis, angles) if angles else None

    def _store_sync(self, station: int, ts: int, width: int) -> None:
        axis = _code(width) & 1
        last = self.sync_x if axis == 0 else self.sync_y
        if station == 0:
            self.current_sync0, self.sync0_width = ts, width
        else:
            self.sync1_width = width
            self.current_sync0 = ts_diff(ts, SYNC_SEPARATION)
        self.frame_width[station][axis] = ts_diff(ts, last[station])
        last[station] = ts
        self.last_sync = ts
        if not _code(width) & 4:  # this station sweeps in this period
            self.station, self.axis, self.current_sync = station, axis, ts

    def _reset(self) -> None:
        self.sweeps, self.stored = {}, False
        self.synchronized = False


def _is_sync(width: int) -> bool:
    return SYNC_MIN_WIDTH < width < SYNC_MAX_WIDTH


def _find_sync_time(pulses: list) -> tuple[int, int]:
    """``findSyncTime``: how many stations a sensor's pulse history shows (0-2) and when its
    first master flash came."""
    if _is_sync(pulses[0][1]):
        after_sweep = False
    elif pulses[0][1] < SWEEP_MAX_WIDTH:
        after_sweep = True
    else:
        return 0, 0
    found0, found1 = [], 0
    for ts, width in pulses[1:]:
        if _is_sync(width):
            if after_sweep:
                found0.append(ts)
                if len(found0) == 2:
                    break
            elif found0:
                if SYNC_MIN_SEPARATION < ts_diff(ts, found0[-1]) < SYNC_MAX_SEPARATION:
                    found1 += 1
                else:
                    return 0, 0
            after_sweep = False
        elif width < SWEEP_MAX_WIDTH:
            after_sweep = True
        else:
            return 0, 0
    if len(found0) == 2 and abs(ts_diff(found0[1], found0[0]) - FRAME_LENGTH) < MAX_FRAME_LENGTH_NOISE:
        return (2 if found1 else 1), found0[0]
    return 0, 0


def _system_sync_time(times: list) -> int | None:
    """``getSystemSyncTime``: the sensors' master-flash times agree modulo a period."""
    if not times:
        return None
    wrapping = any(abs(times[0] - t) > TS_MAX // 2 for t in times)

    def unwrapped(t):
        return t + (1 << TS_BITS) if wrapping and t < TS_MAX // 2 else t
    reference = unwrapped(times[0]) % FRAME_LENGTH
    diffs = [unwrapped(t) % FRAME_LENGTH - reference for t in times[1:]]
    if diffs and max(diffs) - min(diffs) > MAX_FRAME_LENGTH_NOISE:
        return None
    return (times[0] + int(sum(diffs) / len(times))) & TS_MAX
