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


def geometry_errors(estimated: SystemConfig, truth: SystemConfig) -> dict[int, tuple[float, float]]:
    """Per station both configurations place: how far the estimated origin is from the true one
    (m) and by how much its rotation differs (degrees, the angle of the rotation between them),
    in float64 whatever the records hold."""
    errors = {}
    for sid in sorted(set(estimated.geometries) & set(truth.geometries)):
        est, true = estimated.geometries[sid], truth.geometries[sid]
        distance = float(np.linalg.norm(np.asarray(est.origin, float) - np.asarray(true.origin, float)))
        between = np.asarray(est.rotation, float) @ np.asarray(true.rotation, float).T
        # the angle from the rotation's antisymmetric and symmetric parts: exact near zero too
        sine = np.linalg.norm([between[2, 1] - between[1, 2], between[0, 2] - between[2, 0],
                               between[1, 0] - between[0, 1]]) / 2
        cosine = (np.trace(between) - 1) / 2
        errors[sid] = (distance, float(np.degrees(np.arctan2(sine, cosine))))
    return errors
