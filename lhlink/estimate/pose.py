"""Where a stationary recording's Crazyflie stood and which way it faced, from its own log.

The position is the median of its onboard crossing-beam estimates; the yaw is
the one whose predicted sweep angles (the calibration-free model, as the
corrected angles are) best match the median corrected angle of each sensor,
station and sweep, the deck held level. The mock needs both to stand where
the recording did: which of the deck's hits fall close together, and so what
its FPGA loses, depends on the yaw.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from lhlink.protocol.usdlog import UsdLog

from ..errors import EstimatorInputError
from .constants import N_SENSORS, N_SWEEPS, SENSOR_POSITIONS_M
from .measurement import predict
from .system import LighthouseSystem


def stationary_pose(log: UsdLog, system: LighthouseSystem) -> tuple[np.ndarray, float]:
    """``(position (3,), yaw in degrees)`` of a stationary recording."""
    if "lhCrossingBeam" not in log or "lhAngle" not in log:
        raise EstimatorInputError("a stationary pose needs lhCrossingBeam and lhAngle events")
    cb, a = log["lhCrossingBeam"], log["lhAngle"]
    position = np.median(np.stack([cb["x"], cb["y"], cb["z"]], axis=-1), axis=0).astype(float)
    ideal = replace(system, calibrations=np.zeros_like(system.calibrations))
    measured = []
    for station in system.stations[:2]:
        for sweep in range(N_SWEEPS):
            for sensor in range(N_SENSORS):
                pick = (a["sensor"] == sensor) & (a["basestation"] == station) & (a["sweep"] == sweep)
                if pick.any():
                    measured.append((sensor, station, sweep, float(np.median(a["correctedAngle"][pick]))))

    def misfit(yaw_deg: float) -> float:
        sensors = position + SENSOR_POSITIONS_M @ Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix().T
        return sum((predict(sensors[s], np.zeros(3), ideal, st, sw, dtype=np.float64)[0] - v) ** 2
                   for s, st, sw, v in measured)

    grid = np.arange(-180.0, 180.0, 5.0)
    start = float(grid[np.argmin([misfit(y) for y in grid])])
    best = minimize_scalar(misfit, bounds=(start - 5, start + 5), method="bounded",
                           options={"xatol": 0.05})
    return position, float((best.x + 180) % 360 - 180)
