"""system-config.yaml agrees with cflib's LighthouseConfigFileManager both ways."""
from __future__ import annotations

import numpy as np
import pytest
from cflib.localization import LighthouseConfigFileManager

from support import DATASET
from lhlink.protocol import system_config
from lhlink.protocol.errors import SystemConfigError
from lhlink.protocol.lighthouse_mem import SWEEP_FIELDS


def _configs():
    return sorted(DATASET.glob("*/system-config.yaml")) if DATASET else []


def _same_as_cflib(ours, geos, calibs, system_type):
    assert ours.system_type == system_type
    assert sorted(ours.geometries) == sorted(geos) and sorted(ours.calibrations) == sorted(calibs)
    for sid, geo in geos.items():
        assert np.array_equal(ours.geometries[sid].origin, np.float32(geo.origin))
        assert np.array_equal(ours.geometries[sid].rotation, np.float32(geo.rotation_matrix))
    for sid, cal in calibs.items():
        assert ours.calibrations[sid].uid == cal.uid
        for mine, theirs in zip(ours.calibrations[sid].sweeps, cal.sweeps):
            assert all(getattr(mine, f) == getattr(theirs, f) for f in SWEEP_FIELDS)


@pytest.mark.dataset
@pytest.mark.parametrize("path", _configs(), ids=lambda p: p.parent.name)
def test_shared_file_loads_as_cflib_does(path, tmp_path):
    ours = system_config.load(path)
    _same_as_cflib(ours, *LighthouseConfigFileManager.read(str(path)))
    saved = tmp_path / "saved.yaml"
    system_config.dump(ours, saved)
    _same_as_cflib(ours, *LighthouseConfigFileManager.read(str(saved)))
    assert system_config.dumps(system_config.load(saved)) == saved.read_text()


GOOD = """
type: lighthouse_system_configuration
version: '1'
systemType: 2
geos:
  0: {origin: [1, 2, 3], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}
calibs:
  0:
    uid: 5
    sweeps:
    - {phase: 0, tilt: 0, curve: 0, gibmag: 0, gibphase: 0, ogeemag: 0, ogeephase: 0}
    - {phase: 0, tilt: 0, curve: 0, gibmag: 0, gibphase: 0, ogeemag: 0, ogeephase: 0}
"""


@pytest.mark.parametrize("old, new, key", [
    ("systemType: 2", "systemType: 3", "systemType"),
    ("[[1, 0, 0], [0, 1, 0]", "[[1, 0.1, 0], [0, 1, 0]", "geos.0.rotation"),
    ("origin: [1, 2, 3]", "origin: [1, .nan, 3]", "geos.0.origin"),
    ("origin: [1, 2, 3]", "origin: [1, 2]", "geos.0.origin"),
    ("  0: {origin", "  16: {origin", "geos"),
    ("- {phase: 0, tilt: 0, curve: 0, gibmag", "- {tilt: 0, curve: 0, gibmag", "calibs.0.sweeps.0"),
    ("uid: 5", "uid: -1", "calibs.0.uid"),
    ("version: '1'", "version: '2'", "version"),
])
def test_invalid_files_name_the_key(old, new, key):
    assert system_config.loads(GOOD).stations == [0]
    with pytest.raises(SystemConfigError) as e:
        system_config.loads(GOOD.replace(old, new, 1))
    assert e.value.key == key


def test_bad_yaml_names_the_line():
    with pytest.raises(SystemConfigError, match="line"):
        system_config.loads("type: [unclosed\n")
