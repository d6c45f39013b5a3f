"""TUM trajectory text format (``timestamp tx ty tz qx qy qz qw``), as evo and others read it.

One pose per line, seconds and metres, single spaces between the numbers (evo
splits on each space), ``#`` comments; without orientations the identity
quaternion is written.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import output
from .errors import FormatError, excerpt


@dataclass
class Trajectory:
    t_s: np.ndarray
    position: np.ndarray  # (n, 3) m
    quaternion_xyzw: np.ndarray | None = None  # (n, 4), None: orientation unknown


def dumps(trajectory: Trajectory, header: list[str] | tuple[str, ...] = ()) -> str:
    """The poses, after ``header``'s lines as ``#`` comments (what the file holds, for a reader)."""
    n = len(trajectory.t_s)
    q = trajectory.quaternion_xyzw
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if q is None else q
    rows = np.column_stack([trajectory.t_s, trajectory.position, q])
    comments = "".join("# " + " ".join(line.split()) + "\n" for line in header)
    return comments + "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in rows)


def loads(text: str) -> Trajectory:
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.startswith("#")]
    if any(len(r) != 8 for r in rows):
        bad = next(i for i, r in enumerate(rows) if len(r) != 8)
        raise FormatError(f"TUM pose {bad + 1}: expected 8 numbers, got {len(rows[bad])}")
    try:
        data = np.array(rows, dtype=np.float64).reshape(-1, 8)
    except ValueError as e:
        raise FormatError(f"TUM trajectory: {excerpt(e)}") from None
    return Trajectory(data[:, 0], data[:, 1:4], data[:, 4:8])


def load(path: str | os.PathLike) -> Trajectory:
    with open(path, encoding="utf-8") as f:
        return loads(f.read())


def dump(trajectory: Trajectory, path: str | os.PathLike, force: bool = False) -> None:
    output.write(path, dumps(trajectory), force)
