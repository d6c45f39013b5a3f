"""A plain per-record reader of the uSD log format, written from the spec as the tests' oracle.

Deliberately naive: struct.unpack one record at a time, as the published
decoder does. The fast decoder must agree with it on every real log.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np


def read(data: bytes) -> dict:
    version, n_types = struct.unpack_from("<HH", data, 1)
    idx = 5
    types = {}
    result = {}
    for _ in range(n_types):
        event_id, = struct.unpack_from("<H", data, idx)
        idx += 2
        end = data.index(b"\0", idx)
        name = data[idx:end].decode()
        idx = end + 1
        n_vars, = struct.unpack_from("<H", data, idx)
        idx += 2
        fmt, names = "<", []
        for _ in range(n_vars):
            end = data.index(b"\0", idx)
            spec = data[idx:end].decode()
            idx = end + 1
            names.append(spec[:-3])
            fmt += spec[-2]
        types[event_id] = (name, fmt, struct.calcsize(fmt), names)
        result[name] = {"timestamp": [], "timestamp_raw": [], **{n: [] for n in names}}
    stamp = "<HI" if version == 1 else "<HQ"
    head = struct.calcsize(stamp)
    has_crc = zlib.crc32(data[:-4]) == struct.unpack("<I", data[-4:])[0]
    end = len(data) - 4 if has_crc else len(data)
    order = []
    while idx + head <= end:
        event_id, ts = struct.unpack_from(stamp, data, idx)
        name, fmt, size, names = types[event_id]
        if idx + head + size > end:
            break
        values = struct.unpack_from(fmt, data, idx + head)
        idx += head + size
        r = result[name]
        r["timestamp_raw"].append(ts)
        r["timestamp"].append(ts / 1000.0 if version == 2 else float(ts))
        for n, v in zip(names, values):
            r[n].append(v)
        order.append(name)
    arrays = {e: {k: np.array(v) for k, v in d.items()} for e, d in result.items()}
    return {"version": version, "events": arrays, "order": order, "crc_ok": has_crc, "end": idx}
