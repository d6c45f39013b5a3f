"""A decoded log in the forms other tools read: one CSV table per event, or named npz arrays."""
from __future__ import annotations

import io

import numpy as np

from .log import UsdLog


def csv_tables(log: UsdLog) -> dict[str, str]:
    """Per event, a CSV text: ``timestamp, timestamp_raw`` then its fields, one row a record.

    ``timestamp`` is in milliseconds, the name and unit the published decoder
    (cfusdlog) gives it, so a script written for its output reads these
    tables; ``timestamp_raw`` is the integer the file holds (v1: ms, v2: us),
    as ``npz_bytes`` names it too. Floats are written as numpy prints them,
    the shortest text that reads back to the same float32, so no digits are
    invented.
    """
    tables = {}
    for name, event in log.events.items():
        columns = [event.timestamp_ms, event.timestamp_raw] + list(event.fields.values())
        lines = [",".join(["timestamp", "timestamp_raw"] + list(event.fields))]
        if len(event):
            lines += _joined([c.astype(str) for c in columns]).tolist()
        tables[name] = "\n".join(lines) + "\n"
    return tables


def _joined(columns: list[np.ndarray]) -> np.ndarray:
    """Each row's cells joined by commas, pairing neighbours so that a row's text is rebuilt
    log2(columns) times, not once per column (a wide event would take quadratic time)."""
    while len(columns) > 1:
        pairs = [np.char.add(np.char.add(a, ","), b) for a, b in zip(columns[::2], columns[1::2])]
        columns = pairs + columns[len(pairs) * 2:]
    return columns[0]


def npz_bytes(log: UsdLog) -> bytes:
    """Every field as an array named ``event/field`` (and ``event/timestamp`` in ms,
    ``event/timestamp_raw`` as stored), in numpy's ``.npz`` format."""
    arrays = {}
    for name, event in log.events.items():
        arrays[f"{name}/timestamp"] = event.timestamp_ms
        arrays[f"{name}/timestamp_raw"] = event.timestamp_raw
        for field, values in event.fields.items():
            arrays[f"{name}/{field}"] = values
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]  # numpy's stub: allow_pickle
    return buffer.getvalue()
