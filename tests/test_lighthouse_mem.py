"""Lighthouse memory records are byte-compatible with cflib's own packing."""
from __future__ import annotations

import numpy as np
import pytest
from cflib.crazyflie.mem import LighthouseBsCalibration, LighthouseBsGeometry
from hypothesis import given
from hypothesis import strategies as st

from lhlink.protocol.errors import LighthouseMemError
from lhlink.protocol.lighthouse_mem import (CALIBRATION_SIZE, GEOMETRY_SIZE, Calibration, Geometry,
                                     SweepCalibration, calibration_address, geometry_address,
                                     memory_size, record_at, stations_of)

F32 = st.floats(width=32, allow_nan=False)


@given(st.lists(F32, min_size=12, max_size=12), st.booleans())
def test_geometry_packs_like_cflib(values, valid):
    ours = Geometry(values[:3], values[3:], valid)
    theirs = LighthouseBsGeometry()
    theirs.origin = values[:3]
    theirs.rotation_matrix = [values[3:6], values[6:9], values[9:12]]
    theirs.valid = valid
    packed = bytearray()
    theirs.add_mem_data(packed)
    assert ours.to_bytes() == bytes(packed) and len(packed) == GEOMETRY_SIZE
    assert Geometry.from_bytes(bytes(packed)) == ours
    back = LighthouseBsGeometry()
    back.set_from_mem_data(ours.to_bytes())
    assert back.origin == values[:3] and back.valid == valid


@given(st.lists(F32, min_size=14, max_size=14), st.integers(0, 2**32 - 1), st.booleans())
def test_calibration_packs_like_cflib(values, uid, valid):
    ours = Calibration((SweepCalibration(*values[:7]), SweepCalibration(*values[7:])), uid, valid)
    theirs = LighthouseBsCalibration()
    for sweep, chunk in zip(theirs.sweeps, (values[:7], values[7:])):
        (sweep.phase, sweep.tilt, sweep.curve, sweep.gibmag, sweep.gibphase, sweep.ogeemag,
         sweep.ogeephase) = chunk
    theirs.uid, theirs.valid = uid, valid
    packed = bytearray()
    theirs.add_mem_data(packed)
    assert ours.to_bytes() == bytes(packed) and len(packed) == CALIBRATION_SIZE
    assert Calibration.from_bytes(bytes(packed)) == ours


def test_address_map():
    assert geometry_address(3) == 0x300 and calibration_address(15) == 0x1F00
    assert memory_size(16) == 0x1000 + 61 * 16
    assert record_at(0x1000 + 0x100 * 2 + 60) == ("calibration", 2, 60)
    assert record_at(0x100 + 48) == ("geometry", 1, 48)
    for bad in (0x100 + GEOMETRY_SIZE, 0x1000 + CALIBRATION_SIZE, 0x1000 + 0x100 * 16):
        with pytest.raises(LighthouseMemError):
            record_at(bad)
    with pytest.raises(LighthouseMemError):
        geometry_address(16)


@given(st.integers(0, 16), st.integers(0, CALIBRATION_SIZE - 1))
def test_a_memory_size_tells_the_stations_a_build_keeps(stations, slack):
    """The firmware reports 0x1000 + 61 bytes per station (CONFIG_DECK_LIGHTHOUSE_MAX_N_BS)."""
    assert stations_of(memory_size(stations)) == stations
    assert stations_of(memory_size(stations) + slack) == stations


def test_wrong_record_size_is_an_error():
    with pytest.raises(LighthouseMemError, match="48 bytes, expected 49"):
        Geometry.from_bytes(bytes(48))
    assert np.array_equal(Geometry().rotation, np.zeros((3, 3)))
