"""CMSIS-DSP's ``arm_sin_f32`` / ``arm_cos_f32``, which the firmware's calibration model uses.

They are a 512-entry table with linear interpolation, off from the true sine
by up to ~2e-5: small, but enough to flip the calibration's stopping test, so
a bit-faithful replay needs the same approximation.
"""
import math

import numpy as np

_TABLE_SIZE = 512
_SIN_TABLE = np.sin(2 * np.pi * np.arange(_TABLE_SIZE + 1) / _TABLE_SIZE).astype(np.float32)
_INV_TWO_PI = np.float32(0.159154943092)


def _table_sine(turns: np.ndarray) -> np.ndarray:
    n = np.trunc(turns).astype(np.int32)
    n = np.where(turns < 0, n - 1, n)
    frac = turns - n.astype(np.float32)
    findex = np.float32(_TABLE_SIZE) * frac
    index = findex.astype(np.int32)
    wrap = index >= _TABLE_SIZE
    index = np.where(wrap, 0, index)
    findex = np.where(wrap, findex - np.float32(_TABLE_SIZE), findex)
    fract = findex - index.astype(np.float32)
    return (np.float32(1) - fract) * _SIN_TABLE[index] + fract * _SIN_TABLE[index + 1]


def arm_sin_f32(x) -> np.ndarray:
    return _table_sine(np.asarray(x, np.float32) * _INV_TWO_PI)


def arm_cos_f32(x) -> np.ndarray:
    return _table_sine(np.asarray(x, np.float32) * _INV_TWO_PI + np.float32(0.25))


_SIN_LIST = _SIN_TABLE.astype(float).tolist()


def arm_sin_scalar(x: float, cos: bool = False) -> float:
    """The same table sine for one Python float (the EKF's scalar path), in float64 arithmetic.

    A NaN or infinite angle (a diverged filter's) gives NaN, as the table lookup does on the
    Cortex-M4, whose float-to-integer conversion saturates instead of trapping."""
    if not math.isfinite(x):
        return math.nan
    turns = x * 0.159154943092 + (0.25 if cos else 0.0)
    frac = turns - math.floor(turns)
    findex = _TABLE_SIZE * frac
    index = int(findex)
    if index >= _TABLE_SIZE:
        index, findex = 0, findex - _TABLE_SIZE
    fract = findex - index
    return (1.0 - fract) * _SIN_LIST[index] + fract * _SIN_LIST[index + 1]
