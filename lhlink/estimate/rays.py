"""Rays from angle pairs and the closest points of two rays, as the firmware computes them."""
from __future__ import annotations

import numpy as np

from .constants import RAY_DEGENERACY


def _dot(a, b):
    # left-to-right sums, as arm_dot_prod_f32 accumulates three elements
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def ray_directions(lh1_angles: np.ndarray, rotation: np.ndarray, dtype=np.float32) -> np.ndarray:
    """Unit rays in the world frame for LH1-form pairs ``(..., 2)``; ``rotation`` is ``(..., 3, 3)``.

    The ray is the normalised cross product of the two light planes' normals,
    ``(-sin v, 0, cos v) x (sin h, -cos h, 0)``, rotated by the station's rotation.
    """
    h = np.asarray(lh1_angles[..., 0], dtype)
    v = np.asarray(lh1_angles[..., 1], dtype)
    sh, ch, sv, cv = np.sin(h), np.cos(h), np.sin(v), np.cos(v)
    zero = np.zeros_like(h)
    a = np.stack([sh, -ch, zero], axis=-1)
    b = np.stack([-sv, zero, cv], axis=-1)
    local = np.stack([b[..., 1] * a[..., 2] - b[..., 2] * a[..., 1],
                      b[..., 2] * a[..., 0] - b[..., 0] * a[..., 2],
                      b[..., 0] * a[..., 1] - b[..., 1] * a[..., 0]], axis=-1)
    length = np.sqrt(_dot(local, local))
    local = local * (dtype(1) / length)[..., None]
    r = np.asarray(rotation, dtype)
    return np.stack([_dot(r[..., i, :], local) for i in range(3)], axis=-1)


def intersect(origin1, ray1, origin2, ray2, dtype=np.float32):
    """Midpoint and distance of the closest points of two lines, and where they are not parallel.

    Returns ``(midpoint (..., 3), distance (...), ok (...))``; where ``ok`` is
    False (``|a*c - b*b| < 1e-5``) the other values are NaN.
    """
    o1, v1 = np.asarray(origin1, dtype), np.asarray(ray1, dtype)
    o2, v2 = np.asarray(origin2, dtype), np.asarray(ray2, dtype)
    w0 = o1 - o2
    a, b, c = _dot(v1, v1), _dot(v1, v2), _dot(v2, v2)
    d, e = _dot(v1, w0), _dot(v2, w0)
    denom = a * c - b * b
    ok = np.abs(denom) >= dtype(RAY_DEGENERACY)
    denom = np.where(ok, denom, dtype(np.nan))
    t1 = (b * e - c * d) / denom
    t2 = (a * e - b * d) / denom
    pt1 = v1 * t1[..., None] + o1
    pt2 = v2 * t2[..., None] + o2
    mid = (pt1 + pt2) * dtype(0.5)
    gap = pt1 - pt2
    return mid, np.sqrt(_dot(gap, gap)), ok
