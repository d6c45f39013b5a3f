"""Write the packaged four-station room's stations (``lhlink/mock/scenes/four-stations-system-config.yaml``).

A typical LH2 set-up for a 4 x 4 m flight space (x and y from -2 to 2 m): one
station high in each corner of the room, 2.6-2.9 m up and about 0.4 m outside
the flight space, aimed at a point near the centre 0.2-0.5 m above the floor
(so looking 33-37 degrees down) and mounted level to within a degree, as the
stations' wall brackets leave them. Calibrations are drawn like the factory
ones the dataset's stations carry (the public dataset's ``lh2_*/system-config.yaml``
and the cfclient files of other rooms): the first sweep's phase 0 (the
reference), the second's a few milliradians; tilts near -0.05 and +0.05;
curves up to 0.4; gib magnitudes of a few thousandths; ogee magnitudes -0.2 to
-0.46; each value rounded to a half-precision float, as the stations send them
(OOTX, ``lighthouse_calibration.c``).

    python3 tools/four_station_room.py > lhlink/mock/scenes/four-stations-system-config.yaml
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lhlink.protocol import system_config  # noqa: E402
from lhlink.mock.scene import looking_at  # noqa: E402
from lhlink.protocol.lighthouse_mem import Calibration, SweepCalibration  # noqa: E402

CORNERS = ((-2.4, -2.4, 2.75), (2.4, -2.4, 2.65), (2.4, 2.4, 2.9), (-2.4, 2.4, 2.6))
"""Channels 1-4 (0-3 onboard) around the room, counter-clockwise seen from above."""
SEED = 2026


def half(x: float) -> float:
    return float(np.float16(x))


def calibration(rng: np.random.Generator) -> Calibration:
    sweeps = []
    for k, tilt in enumerate((-0.05, 0.05)):
        sweeps.append(SweepCalibration(
            phase=0.0 if k == 0 else half(rng.normal(0, 0.003)),
            tilt=half(tilt + rng.normal(0, 0.004)),
            curve=half(rng.uniform(-0.4, 0.4)),
            gibmag=half(rng.normal(0, 0.003)),
            gibphase=half(rng.uniform(0, np.pi)),
            ogeemag=half(rng.uniform(-0.46, -0.2)),
            ogeephase=half(rng.uniform(0, 2.5))))
    return Calibration(tuple(sweeps), int(rng.integers(1 << 31, 1 << 32)), True)


def room() -> system_config.SystemConfig:
    rng = np.random.default_rng(SEED)
    geos, cals = {}, {}
    for sid, corner in enumerate(CORNERS):
        origin = np.array(corner)
        target = np.array([rng.normal(0, 0.15), rng.normal(0, 0.15), rng.uniform(0.2, 0.5)])
        geos[sid] = looking_at(origin, target, np.radians(rng.normal(0, 0.7)))
        cals[sid] = calibration(rng)
    return system_config.SystemConfig(2, geos, cals)


if __name__ == "__main__":
    sys.stdout.write(system_config.dumps(room()))
