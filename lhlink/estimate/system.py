"""A Lighthouse system as arrays the vectorised estimators index by station id."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lhlink.protocol.lighthouse_mem import MAX_STATIONS
from lhlink.protocol.system_config import SystemConfig

from .calibration import calibration_table


@dataclass(frozen=True)
class LighthouseSystem:
    system_type: int
    origins: np.ndarray  # [station, 3] float32
    rotations: np.ndarray  # [station, 3, 3] float32, rotor frame -> world
    calibrations: np.ndarray  # [station, sweep, field] (exact float32 values)
    valid: np.ndarray  # [station] both geometry and calibration known

    @classmethod
    def from_config(cls, config: SystemConfig) -> "LighthouseSystem":
        origins = np.zeros((MAX_STATIONS, 3), np.float32)
        rotations = np.zeros((MAX_STATIONS, 3, 3), np.float32)
        for sid, geo in config.geometries.items():
            origins[sid], rotations[sid] = geo.origin, geo.rotation
        valid = np.zeros(MAX_STATIONS, bool)
        valid[config.stations] = True
        return cls(config.system_type, origins, rotations,
                   calibration_table(config.calibrations, MAX_STATIONS), valid)

    @property
    def stations(self) -> list[int]:
        return np.flatnonzero(self.valid).tolist()
