"""TUM trajectory text format (``timestamp tx ty tz qx qy qz qw``), as evo and others read it."""
from __future__ import annotations

import numpy as np


def dumps(t_s: np.ndarray, position: np.ndarray, quaternion_xyzw: np.ndarray | None = None) -> str:
    """One pose per line; without orientations the identity quaternion is written."""
    n = len(t_s)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if quaternion_xyzw is None else quaternion_xyzw
    rows = np.column_stack([t_s, position, q])
    return "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in rows)


def loads(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.startswith("#")]
    data = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return data[:, 0], data[:, 1:4], data[:, 4:8]
