"""The dataset's motion-capture files, ``mocapNN.npy``: one row per camera frame.

Columns: camera timestamp in milliseconds, then x, y, z in metres of the mean
of the four active markers; a row is NaN where not exactly four were seen.
Stored as a plain float64 ``.npy`` (loaded with ``allow_pickle=False``).
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass

import numpy as np

from .errors import FormatError


class MocapFormatError(FormatError):
    """A mocap file is not an (N, 4) float array of time and position."""


@dataclass
class Mocap:
    t_ms: np.ndarray  # camera clock
    position: np.ndarray  # (N, 3) m, NaN where the markers were not all seen

    @property
    def valid(self) -> np.ndarray:
        return ~np.isnan(self.position).any(axis=1)


def load(source: str | os.PathLike | bytes) -> Mocap:
    try:
        data = np.load(io.BytesIO(source) if isinstance(source, bytes) else source,
                       allow_pickle=False)
    except (ValueError, EOFError, OSError) as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise MocapFormatError(f"{source}: not a numpy .npy array ({e})") from None
    if data.ndim != 2 or data.shape[1] != 4 or data.dtype.kind != "f":
        raise MocapFormatError(f"{source}: expected an (N, 4) float array, got "
                               f"{data.shape} {data.dtype}")
    if len(data) < 2 or np.isnan(data[:, 0]).any() or np.any(np.diff(data[:, 0]) <= 0):
        raise MocapFormatError(f"{source}: timestamps must be finite and increasing")
    return Mocap(data[:, 0].astype(np.float64), data[:, 1:4].astype(np.float64))


def dumps(mocap: Mocap) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.column_stack([mocap.t_ms, mocap.position]).astype(np.float64),
            allow_pickle=False)
    return buffer.getvalue()
