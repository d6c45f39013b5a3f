"""cfclient's ``system-config.yaml``: a Lighthouse system's stations, as users save it.

The same file cfclient and cflib's ``LighthouseConfigFileManager`` read and
write: ``systemType``, ``geos`` (origin, row-major rotation) and ``calibs``
(two sweeps of seven values, and the station's uid) per base station.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from . import output, safe_yaml
from .errors import SystemConfigError, excerpt
from .lighthouse_mem import (MAX_STATIONS, SWEEP_FIELDS, Calibration, Geometry,
                             SweepCalibration)

FILE_TYPE = "lighthouse_system_configuration"
FILE_VERSION = "1"
SYSTEM_TYPES = {1: "LH1", 2: "LH2"}
ORTHONORMAL_TOLERANCE = 1e-3


@dataclass
class SystemConfig:
    system_type: int = 2
    geometries: dict[int, Geometry] = field(default_factory=dict)
    calibrations: dict[int, Calibration] = field(default_factory=dict)

    @property
    def stations(self) -> list[int]:
        """Stations with both geometry and calibration, the ones estimators can use."""
        return sorted(set(self.geometries) & set(self.calibrations))


def load(path: str | os.PathLike) -> SystemConfig:
    """Read and validate a file; problems raise SystemConfigError naming file and key."""
    text = safe_yaml.read_text(path, SystemConfigError)
    try:
        return loads(text)
    except SystemConfigError as e:
        raise SystemConfigError(f"{path}: {e}") from None


def loads(text: str) -> SystemConfig:
    data = safe_yaml.loads(text, SystemConfigError)
    if not isinstance(data, dict):
        raise SystemConfigError("not a mapping of settings")
    if data.get("type") != FILE_TYPE:
        raise SystemConfigError(f"is not {FILE_TYPE!r}", "type")
    if str(data.get("version")) != FILE_VERSION:
        raise SystemConfigError(f"unsupported version {excerpt(repr(data.get('version')))}",
                                "version")
    system_type = data.get("systemType", 2)
    if not isinstance(system_type, int) or system_type not in SYSTEM_TYPES:  # a list: unhashable
        raise SystemConfigError(f"{excerpt(repr(system_type))} is not 1 (LH1) or 2 (LH2)",
                                "systemType")
    geos = {sid: _geometry(v, f"geos.{sid}") for sid, v in _stations(data, "geos").items()}
    calibs = {sid: _calibration(v, f"calibs.{sid}") for sid, v in _stations(data, "calibs").items()}
    return SystemConfig(system_type, geos, calibs)


def dumps(config: SystemConfig) -> str:
    """The file text, in the layout cflib's writer produces (valid stations only)."""
    data = {
        "type": FILE_TYPE,
        "version": FILE_VERSION,
        "systemType": config.system_type,
        "geos": {sid: {"origin": [float(x) for x in g.origin],
                       "rotation": [[float(x) for x in row] for row in g.rotation]}
                 for sid, g in sorted(config.geometries.items()) if g.valid},
        "calibs": {sid: {"sweeps": [{name: float(getattr(s, name)) for name in SWEEP_FIELDS}
                                    for s in c.sweeps],
                         "uid": int(c.uid)}
                   for sid, c in sorted(config.calibrations.items()) if c.valid},
    }
    return yaml.safe_dump(data)


def dump(config: SystemConfig, path: str | os.PathLike, force: bool = False) -> None:
    output.write(path, dumps(config), force)


def _stations(data: dict, key: str) -> dict[int, object]:
    section = data.get(key) or {}
    if not isinstance(section, dict):
        raise SystemConfigError("must map station ids to records", key)
    for sid in section:
        if not isinstance(sid, int) or isinstance(sid, bool) or not 0 <= sid < MAX_STATIONS:
            raise SystemConfigError(f"station id {excerpt(repr(sid))} is not 0..{MAX_STATIONS - 1}",
                                    key)
    return section


def _numbers(value, shape: tuple[int, ...], key: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SystemConfigError(f"expected numbers of shape {shape}", key) from None
    if array.shape != shape:
        raise SystemConfigError(f"expected shape {shape}, got {array.shape}", key)
    if not np.all(np.isfinite(array)):
        raise SystemConfigError("holds a non-finite number", key)
    return array


def _geometry(value, key: str) -> Geometry:
    if not isinstance(value, dict):
        raise SystemConfigError("must have origin and rotation", key)
    origin = _numbers(value.get("origin"), (3,), key + ".origin")
    rotation = _numbers(value.get("rotation"), (3, 3), key + ".rotation")
    error = np.abs(rotation @ rotation.T - np.eye(3)).max()
    if error > ORTHONORMAL_TOLERANCE or abs(np.linalg.det(rotation) - 1) > ORTHONORMAL_TOLERANCE:
        raise SystemConfigError(f"is not a rotation matrix (off by {error:.2g})", key + ".rotation")
    return Geometry(origin, rotation, True)


def _calibration(value, key: str) -> Calibration:
    if not isinstance(value, dict):
        raise SystemConfigError("must have sweeps and uid", key)
    sweeps = value.get("sweeps")
    if not isinstance(sweeps, list) or len(sweeps) != 2:
        raise SystemConfigError("must list two sweeps", key + ".sweeps")
    parsed = []
    for i, sweep in enumerate(sweeps):
        where = f"{key}.sweeps.{i}"
        if not isinstance(sweep, dict):
            raise SystemConfigError("must map calibration fields to numbers", where)
        missing = [name for name in SWEEP_FIELDS if name not in sweep]
        if missing:
            raise SystemConfigError(f"missing {', '.join(missing)}", where)
        values = {}
        for name in SWEEP_FIELDS:
            number = sweep[name]
            if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number):
                raise SystemConfigError(f"{excerpt(repr(number))} is not a finite number",
                                        f"{where}.{name}")
            values[name] = float(number)
        parsed.append(SweepCalibration(**values))
    uid = value.get("uid")
    if isinstance(uid, bool) or not isinstance(uid, int) or not 0 <= uid < 2 ** 32:
        raise SystemConfigError(f"{excerpt(repr(uid))} is not a 32-bit unsigned integer",
                                key + ".uid")
    return Calibration((parsed[0], parsed[1]), uid, True)
