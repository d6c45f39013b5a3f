"""Crossing beam fed live, sweep frame by sweep frame, by the firmware's arrival rule.

Offline replay sees whole processing cycles; a live pipeline (the mock's
Lighthouse deck) sees one station's sweeps at a time and must decide when to
estimate as the firmware does:

- an estimate is attempted when a station's frame (both sweeps) arrives: LH1
  pairs station 1 with station 0; LH2 looks for another station whose sensor 0
  has both sweeps, searching upward from the current one and wrapping;
- a station's angles are cleared once used, and a station not seen since the
  current one was last seen is cleared as outdated;
- LH2 frames are thinned at random to at most ``lighthouse.lh2maxRate`` per
  second before estimation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import crossing_beam
from .calibration import correct
from .constants import LH1, LH2_MAX_RATE_HZ, N_SENSORS
from .system import LighthouseSystem


@dataclass(frozen=True)
class LiveEstimate:
    t_ms: float
    position: np.ndarray  # (3,) m
    delta: float
    stations: tuple[int, int]


class LiveCrossingBeam:
    def __init__(self, system: LighthouseSystem, max_rate_hz: float | None = LH2_MAX_RATE_HZ,
                 rng: np.random.Generator | None = None):
        self.system = system
        self.max_rate_hz = max_rate_hz if system.system_type != LH1 else None
        self.rng = rng or np.random.default_rng(0)
        n = len(system.valid)
        self.angles = np.full((n, N_SENSORS, 2), np.nan, np.float32)  # corrected, per station
        self.seen_at = np.full(n, -1)  # arrival counter of each station's last frame
        self.frames = 0
        self._last_t = np.full(n, np.nan)
        self._rate = np.zeros(n)

    def feed(self, t_ms: float, station: int, raw: np.ndarray) -> LiveEstimate | None:
        """One station frame: raw angles ``(4 sensors, 2 sweeps)``, NaN where a sweep was missed."""
        if not self.system.valid[station] or not self._keep(t_ms, station):
            return None
        previous = self.seen_at[station]
        self.frames += 1
        self.seen_at[station] = self.frames
        outdated = (self.seen_at < previous) & (np.arange(len(self.seen_at)) != station)
        self.angles[outdated] = np.nan
        raw = np.asarray(raw, np.float32)
        both = ~np.isnan(raw).any(axis=1)
        self.angles[station] = np.nan
        if both.any():
            calib = np.broadcast_to(self.system.calibrations[station], (int(both.sum()), 2, 7))
            self.angles[station, both] = correct(raw[both], calib, self.system.system_type)
        other = self._partner(station)
        if other is None:
            return None
        pair = (min(station, other), max(station, other))
        state = self.angles[list(pair)].transpose(1, 0, 2)[None]  # (1, sensor, station, sweep)
        self.angles[list(pair)] = np.nan
        if np.isnan(state).any():
            return None
        pos, delta, ok = crossing_beam.estimate(state, self.system, pair)
        return LiveEstimate(t_ms, pos[0], float(delta[0]), pair) if ok[0] else None

    def _complete(self, station: int, sensors=slice(None)) -> bool:
        return not np.isnan(self.angles[station, sensors]).any()

    def _partner(self, station: int) -> int | None:
        if self.system.system_type == LH1:
            return 0 if station == 1 and self._complete(0) and self._complete(1) else None
        if not self._complete(station, 0):
            return None
        n = len(self.seen_at)
        for k in range(1, n):
            other = (station + k) % n
            if self.system.valid[other] and self._complete(other, 0):
                return other
        return None

    def _keep(self, t_ms: float, station: int) -> bool:
        """Random thinning to at most max_rate_hz frames per station."""
        if self.max_rate_hz is None:
            return True
        last = self._last_t[station]
        self._last_t[station] = t_ms
        if np.isnan(last) or t_ms <= last:
            return True
        rate = 1000.0 / (t_ms - last)
        self._rate[station] = rate if self._rate[station] == 0 else 0.9 * self._rate[station] + 0.1 * rate
        return self.rng.random() < min(1.0, self.max_rate_hz / self._rate[station])
