"""The dataset's motion-capture files, ``mocapNN.npy``: one row per camera frame.

Columns: camera timestamp in milliseconds, then x, y, z in metres of the mean
of the active markers (the deck's geometric centre); a row is NaN where not
all markers were seen. Some recordings (the flow-deck folders) append every
marker's own x, y, z after the centroid, so a row holds ``4 + 3k`` values for
``k`` markers; those give the body's orientation, which the centroid alone
cannot. Stored as a plain float64 ``.npy``, read without pickles, and only when the
header's shape fits the bytes that follow it (a header may claim terabytes).
"""
from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.lib import format as npy_format

from . import output
from .errors import FormatError, excerpt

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
    return _from_array(_read_npy(io.BytesIO(data), len(data), "mocap data"), "mocap data")


def load(path: str | os.PathLike) -> Mocap:
    """Read and check a ``mocapNN.npy`` file (a missing file raises FileNotFoundError)."""
    try:
        with open(path, "rb") as f:
            data = _read_npy(f, os.fstat(f.fileno()).st_size, path)
    except FileNotFoundError:
        raise
    except OSError as e:
        raise MocapFormatError(f"{path}: cannot read ({e.strerror or e})") from None
    return _from_array(data, path)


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


_HEADER_READERS = {(1, 0): npy_format.read_array_header_1_0,
                   (2, 0): npy_format.read_array_header_2_0}


def _read_npy(f, size: int, where) -> np.ndarray:
    """The array of an open ``.npy`` file of ``size`` bytes, read only once its header's
    shape and type are known to fit what follows the header."""
    try:
        version = npy_format.read_magic(f)
        if version not in _HEADER_READERS:
            raise ValueError(f".npy format version {version[0]}.{version[1]}")
        shape, fortran_order, dtype = _HEADER_READERS[version](f)
    except (ValueError, EOFError, SyntaxError) as e:
        raise MocapFormatError(f"{where}: not a numpy .npy array ({excerpt(e)})") from None
    if dtype.hasobject:
        raise MocapFormatError(f"{where}: holds Python objects (a pickle), not numbers")
    if any(d < 0 for d in shape):
        raise MocapFormatError(f"{where}: its header's shape {excerpt(shape)} is negative")
    needed = math.prod(shape) * dtype.itemsize
    if needed > size - f.tell():
        raise MocapFormatError(f"{where}: its header's shape {excerpt(shape)} takes {needed} "
                               f"bytes, the file holds {size - f.tell()} after the header")
    flat = np.frombuffer(f.read(needed), dtype)
    return flat.reshape(shape[::-1]).T if fortran_order else flat.reshape(shape)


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
