"""Replay source: the mock plays a recorded log's raw Lighthouse angles (and IMU) instead of simulating.

The recorded experiment is re-run against the mock: each processing cycle of
the log's ``lhAngle`` stream reaches the onboard pipeline at its recorded
time (relative to the log's start), its stations are corrected with the
recording's calibration and a cycle with all four sensors from two stations
gives a crossing-beam estimate, as the recording's firmware did.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lhlink.protocol import system_config, usdlog

from ..errors import EstimatorInputError, LhlinkError
from ..estimate.crossing_beam_replay import angle_events, recorded_cycles
from .crazyflie import SimCrazyflie
from .decks.lighthouse import LighthouseDeck

START_S = 0.5  # simulated time of the log's first angle


class ReplayLighthouseDeck(LighthouseDeck):
    replaying = True  # a client coming later finds the recording at its time: the mock never rests

    def __init__(self, base: LighthouseDeck, log: usdlog.UsdLog):
        self.__dict__.update(base.__dict__)
        t0 = angle_events(log).timestamp_ms[0]
        self._frames = [(START_S + (t_end - t0) / 1000, [(sid, raw) for sid, _, raw in stations])
                        for t_end, stations in recorded_cycles(log)]  # (sim time, [(station, raw)])
        self._k = 0

    def next_time(self) -> float:
        return self._frames[self._k][0] if self._k < len(self._frames) else np.inf

    def fire(self, t_s: float, cf_us, pose) -> None:
        _, stations = self._frames[self._k]
        self._k += 1
        self.last_frame_s = t_s
        corrected = {}
        for station, raw in stations:
            c = self.feed(cf_us(t_s), station, raw, live=False, returns=True)
            if c is not None:
                corrected[station] = c
        full = [s for s in sorted(corrected) if not np.isnan(corrected[s]).any()]
        if self.method == 0 and len(full) >= 2:
            pair = full[:2]
            state = np.stack([corrected[s] for s in pair], axis=1)  # (sensor, station, sweep)
            self.feed_cycle(cf_us(t_s), pair, state)

    @property
    def finished(self) -> bool:
        return self._k >= len(self._frames)


def attach_replay(cf: SimCrazyflie, log_path: Path, config_path: Path) -> ReplayLighthouseDeck:
    """Make ``cf`` play ``log_path``: its Lighthouse memory takes the recording's configuration.
    A log that cannot be played raises EstimatorInputError naming it, before ``cf`` changes."""
    config = system_config.load(config_path)  # its errors name the file
    try:
        log = usdlog.load(log_path)
        deck = ReplayLighthouseDeck(cf.lighthouse, log)
        imu = {}
        if "fixedFrequency" in log and "gyro.x" in log["fixedFrequency"].fields:
            ff = log["fixedFrequency"]
            t_s = START_S + (ff.timestamp_ms - angle_events(log).timestamp_ms[0]) / 1000
            imu = {f"{group}.{axis}": np.asarray(ff[f"{group}.{axis}"], float)
                   for group in ("gyro", "acc") for axis in "xyz"}
    except LhlinkError as e:  # a malformed log (FormatError) among them
        raise EstimatorInputError(f"{log_path}: {e}") from None
    cf.lighthouse_memory.clear()
    cf.lighthouse_memory.load(config.geometries, config.calibrations)
    cf.lighthouse.system_type = deck.system_type = config.system_type
    cf.lighthouse = deck
    for name, values in imu.items():
        cf.logvars.bind(name, get=lambda v=values: float(np.interp(cf.t, t_s, v)))
    return deck
