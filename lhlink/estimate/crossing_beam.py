"""The crossing-beam position estimate: two stations' rays per sensor, averaged over the deck."""
from __future__ import annotations

import numpy as np

from .calibration import lh2_to_lh1
from .constants import LH2, N_SENSORS
from .rays import intersect, ray_directions
from .system import LighthouseSystem


def _sensor_mean(values: np.ndarray, dtype) -> np.ndarray:
    # the firmware sums the four sensors in order, then divides by the count used
    total = values[:, 0]
    for s in range(1, N_SENSORS):
        total = total + values[:, s]
    return total / dtype(N_SENSORS)


def crossing_points(corrected: np.ndarray, system: LighthouseSystem, stations: tuple[int, int],
                    dtype=np.float32):
    """Each sensor's two rays and where they cross, from corrected angles ``[sample, sensor,
    2 stations, 2 sweeps]``: ``(midpoint (n, sensor, 3), distance (n, sensor), ok (n, sensor),
    ray1, ray2 (n, sensor, 3))``, NaN where the rays are too close to parallel."""
    pairs = np.asarray(corrected, dtype)
    if system.system_type == LH2:
        pairs = lh2_to_lh1(pairs, dtype)
    s1, s2 = stations
    ray1 = ray_directions(pairs[:, :, 0], system.rotations[s1], dtype)
    ray2 = ray_directions(pairs[:, :, 1], system.rotations[s2], dtype)
    mid, dist, ok = intersect(system.origins[s1], ray1, system.origins[s2], ray2, dtype)
    return mid, dist, ok, ray1, ray2


def estimate(corrected: np.ndarray, system: LighthouseSystem, stations: tuple[int, int],
             dtype=np.float32):
    """Crossing-beam estimates from corrected angles ``[sample, sensor, 2 stations, 2 sweeps]``.

    ``stations`` names the two stations of axis 2 (the first gives ray 1).
    Returns ``(position (n, 3), delta (n,), ok (n,))``: position and delta are
    the means over the four sensors; ``ok`` is False where any sensor's rays
    are too close to parallel.
    """
    mid, dist, ok, _, _ = crossing_points(corrected, system, stations, dtype)
    return _sensor_mean(mid, dtype), _sensor_mean(dist, dtype), ok.all(axis=1)
