"""The dataset's motion-capture files, ``mocapNN.npy``: one row per camera frame.

Columns: camera timestamp in milliseconds, then x, y, z in metres of the mean
of the active markers (the deck's geometric centre); a row is NaN where not
all markers were seen. Some recordings (the flow-deck folders) append every
marker's own x, y, z after the centroid, so a row holds ``4 + 3k`` values for
``k`` markers; those give the body's orientation, which the centroid alone
cannot. Stored as a plain float64 ``.npy`` (loaded with ``allow_pickle=False``).
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass

import numpy as np

from . import output
from .errors import FormatError

TIME_AND_CENTROID = 4
"""Columns every mocap file has: time (ms), then the centroid's x, y, z."""
CENTROID_TOLERANCE_M = 1e-6
"""Where a file also holds the markers, its centroid column must be their mean to this."""


class MocapFormatError(FormatError):
    """A mocap file is not an (N, 4 + 3k) float array of time, centroid and markers."""


@dataclass
class Mocap:
    t_ms: np.ndarray  # camera clock
    position: np.ndarray  # (N, 3) m, NaN where the markers were not all seen
    markers: np.ndarray | None = None  # (N, k, 3) m, each marker's own position, if recorded

    @property
    def valid(self) -> np.ndarray:
        return ~np.isnan(self.position).any(axis=1)


def loads(data: bytes) -> Mocap:
    """A mocap file's bytes as a :class:`Mocap`; a malformed one raises MocapFormatError."""
    return _from_array(_read_npy(io.BytesIO(data), "mocap data"), "mocap data")


def load(path: str | os.PathLike) -> Mocap:
    """Read and check a ``mocapNN.npy`` file (a missing file raises FileNotFoundError)."""
    return _from_array(_read_npy(path, path), path)


def dumps(mocap: Mocap) -> bytes:
    """The ``.npy`` bytes: time, centroid, and the markers when the recording has them."""
    columns = [mocap.t_ms[:, None], mocap.position]
    if mocap.markers is not None:
        columns.append(mocap.markers.reshape(len(mocap.t_ms), -1))
    buffer = io.BytesIO()
    np.save(buffer, np.hstack(columns).astype(np.float64), allow_pickle=False)
    return buffer.getvalue()


def dump(mocap: Mocap, path: str | os.PathLike, force: bool = False) -> None:
    output.write(path, dumps(mocap), force)


def _read_npy(source, where) -> np.ndarray:
    try:
        return np.load(source, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (ValueError, EOFError, OSError) as e:
        raise MocapFormatError(f"{where}: not a numpy .npy array ({e})") from None


def _from_array(data: np.ndarray, where) -> Mocap:
    if data.ndim != 2 or data.dtype.kind != "f" or data.shape[1] < TIME_AND_CENTROID \
            or (data.shape[1] - TIME_AND_CENTROID) % 3:
        raise MocapFormatError(f"{where}: expected an (N, 4) or (N, 4 + 3k) float array, got "
                               f"{data.shape} {data.dtype}")
    if len(data) < 2 or np.isnan(data[:, 0]).any() or np.any(np.diff(data[:, 0]) <= 0):
        raise MocapFormatError(f"{where}: timestamps must be finite and increasing")
    t = data[:, 0].astype(np.float64)
    position = data[:, 1:4].astype(np.float64)
    markers = None
    if data.shape[1] > TIME_AND_CENTROID:
        markers = data[:, 4:].astype(np.float64).reshape(len(data), -1, 3)
        both = ~np.isnan(position).any(axis=1) & ~np.isnan(markers).any(axis=(1, 2))
        off = np.abs(markers[both].mean(axis=1) - position[both])
        if len(off) and off.max() > CENTROID_TOLERANCE_M:
            row = int(np.flatnonzero(both)[off.max(axis=1).argmax()])
            raise MocapFormatError(f"{where}: row {row}: the centroid columns are not the mean of "
                                   f"the {markers.shape[1]} markers (off by {off.max():.2g} m)")
    return Mocap(t, position, markers)
