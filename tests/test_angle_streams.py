"""The sweep-angle streams (issue 26): the packets' codec and half floats (num.c, both builds),
the matched stream's group rules (crtp_localization_service.c), and cflib's own readers,
unmodified, receiving both streams from the mock with the angles the mock corrected."""
from __future__ import annotations

import struct
import threading
from dataclasses import replace

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.localization import (LighthouseMatchedSweepAngleReader,
                                LighthouseSweepAngleAverageReader, LighthouseSweepAngleReader)
from cflib.utils.encoding import fp16_to_float
from hypothesis import given
from hypothesis import strategies as st

from support import mock_server, set_param
from lhlink.estimate import measurement
from lhlink.estimate.calibration import correct, lh2_to_lh1
from lhlink.estimate.constants import LH2, SENSOR_POSITIONS_M
from lhlink.estimate.registry import DATASET_BUILD, IDEAL
from lhlink.estimate.system import LighthouseSystem
from lhlink.mock.decks.lighthouse import Noise
from lhlink.mock.memories import LighthouseMemory
from lhlink.mock.motion import Stationary
from lhlink.mock.scene import load
from lhlink.mock.services.localization import AngleStreams
from lhlink.mock.variables import Registry
from lhlink.protocol import angle_stream
from lhlink.protocol.crtp import Localization, Param, Port
from lhlink.protocol.errors import FormatError
from lhlink.protocol.firmware import FIRMWARE_RELEASE

ANGLE = st.floats(-1.0, 1.0, width=32)


# --- the codec ---------------------------------------------------------------------------------

@given(st.floats(-60000.0, 60000.0, width=32).filter(lambda v: abs(v) >= 2 ** -14))
def test_single2half_rounds_to_within_half_an_ulp_and_cflib_reads_it(value):
    bits = angle_stream.single2half(value)
    signed = struct.unpack("<h", struct.pack("<H", bits))[0]  # cflib unpacks it signed
    half = fp16_to_float(signed)
    assert half == angle_stream.half2single(bits)
    assert abs(half - value) <= abs(value) * 2 ** -11 * 1.0001


@given(st.floats(-60000.0, 60000.0, width=32).filter(lambda v: abs(v) >= 2 ** -14))
def test_2021s_single2half_loses_the_carry_where_the_exponents_low_bit_is_set(value):
    new, old = angle_stream.single2half(value), angle_stream.single2half(value, carry=False)
    num = struct.unpack("<I", struct.pack("<f", value))[0]
    overflows = ((num >> 13) & 0x3FF) == 0x3FF and (num >> 12) & 1
    if overflows and (new >> 10) & 1 == 0:  # the carry set the exponent's low bit: ORed away
        assert angle_stream.half2single(old) == pytest.approx(angle_stream.half2single(new) / 2)
    else:
        assert old == new


def test_single2half_flushes_tiny_values_and_saturates_large_ones():
    assert angle_stream.single2half(1e-6) == 0
    assert angle_stream.single2half(1e6) == 0x7C00 and angle_stream.single2half(-1e6) == 0xFC00
    assert angle_stream.single2half(float("nan")) == 0x7E00


@given(st.integers(0, 15), st.lists(st.tuples(ANGLE, ANGLE), min_size=4, max_size=4),
       st.none() | st.tuples(st.integers(0, 255), st.integers(0, 15)))
def test_a_packet_reads_back_sensor_0_exactly_and_the_others_to_half_precision(station, angles, group):
    payload = angle_stream.dumps(station, angles, group)
    assert len(payload) == (23 if group else 22) and len(payload) + 1 <= 31  # one CRTP packet
    packet = angle_stream.loads(payload)
    assert packet.station == station
    assert packet.angles[0] == tuple(np.float32(a) for a in angles[0])
    for k in range(1, 4):
        for sweep in range(2):
            diff = np.float32(np.float32(angles[0][sweep]) - np.float32(angles[k][sweep]))
            assert packet.angles[k][sweep] == pytest.approx(
                float(np.float32(angles[0][sweep])) - float(diff), abs=abs(float(diff)) * 2 ** -11
                + 2 ** -14)
    if group is not None:
        assert (packet.group_id, packet.group_stations) == (group[0] & 15, group[1])


@pytest.mark.parametrize("payload, message", [
    (b"", "not a Lighthouse angle-stream packet"),
    (bytes([11, 1]), "not a Lighthouse angle-stream packet (type 11)"),
    (bytes([10]) + bytes(20), "21 bytes, not 22"),
    (bytes([12]) + bytes(23), "24 bytes, not 23"),
])
def test_a_packet_of_another_kind_or_size_is_refused(payload, message):
    with pytest.raises(FormatError, match=message.replace("(", r"\(").replace(")", r"\)")):
        angle_stream.loads(payload)


# --- the service's rules, without a link ----------------------------------------------------------

class Streams:
    """An AngleStreams on the packaged scene's calibrations, its parameters and what it sent."""

    def __init__(self, build=FIRMWARE_RELEASE, **params):
        scene = load()
        self.params = Registry.firmware("param")
        for name, value in params.items():
            self.params.by_name(f"locSrv.{name}").set(value)
        memory = LighthouseMemory()
        memory.load(scene.system.geometries, scene.system.calibrations)
        self.outbox: list = []
        self.streams = AngleStreams(self.params, memory, lambda: LH2, self.outbox, build)
        self.raw = np.full((4, 2), 0.1, np.float32)

    def frame(self, t_ms: float, station: int, raw=None) -> None:
        self.streams.send(int(t_ms * 1000), station, self.raw if raw is None else raw)

    def packets(self, kind: int) -> list:
        return [angle_stream.loads(p.data) for p in self.outbox
                if p.port == Port.LOCALIZATION and p.data[0] == kind]


def test_nothing_is_sent_until_a_stream_is_enabled():
    s = Streams()
    for k in range(10):
        s.frame(20 * k, k % 2)
    assert s.outbox == []


def test_the_single_stream_sends_each_station_frame_corrected_and_in_lh1_form():
    s = Streams(enLhAngleStream=1)
    s.frame(0, 1)
    (packet,) = s.packets(Localization.LH_ANGLE_STREAM)
    calib = LighthouseSystem.from_config(load().system).calibrations[1]
    expected = lh2_to_lh1(correct(s.raw, np.broadcast_to(calib, (4, 2, 7)), LH2))
    assert packet.station == 1
    assert np.allclose(packet.angles, expected, atol=2e-5)


def test_a_sensor_missed_sends_what_it_held_and_a_station_without_calibration_nothing():
    s = Streams(enLhAngleStream=1)
    s.frame(0, 0)
    missed = s.raw.copy()
    missed[2] = np.nan
    missed[[0, 1, 3]] += np.float32(0.05)
    s.frame(20, 0, missed)
    first, second = s.packets(Localization.LH_ANGLE_STREAM)
    held, moved = np.subtract(second.angles, first.angles)[[2, 0]]
    assert np.abs(held).max() < 1e-4 and abs(moved[0]) > 0.01  # held, to half precision
    s.frame(40, 5)  # the scene has no station 5: no calibration
    no_second_sweep = s.raw.copy()
    no_second_sweep[:, 1] = np.nan
    s.frame(60, 0, no_second_sweep)  # usePulseResult goes on only at a second sweep
    assert len(s.packets(Localization.LH_ANGLE_STREAM)) == 2


def test_a_matched_group_holds_each_station_once_and_goes_at_the_next_frame_after_its_time():
    s = Streams(enLhMtchStm=255)
    for t, station in [(100, 0), (104, 1), (110, 0), (120, 1), (130, 0), (134, 1), (150, 0)]:
        s.frame(t, station)
    groups = s.packets(Localization.LH_MATCHED_ANGLE_STREAM)
    # group 0 opens at 100 ms and ends at 125: stations 0, 1 (0 again at 110 and 1 at 120 are
    # not added); the frame at 130 sends it and opens group 1 (130, 134), which 150 would send
    # only after 155
    assert [(p.station, p.group_id, p.group_stations) for p in groups] == [(0, 0, 2), (1, 0, 2)]
    s.frame(160, 1)
    assert [(p.station, p.group_id) for p in s.packets(Localization.LH_MATCHED_ANGLE_STREAM)][2:] \
        == [(0, 1), (1, 1)]


def test_a_matched_group_needs_its_minimum_of_stations_and_goes_stale_after_500_ms():
    s = Streams(enLhMtchStm=255, minBsLhMtchStm=3)
    for t, station in [(100, 0), (104, 1), (130, 0)]:
        s.frame(t, station)
    assert s.packets(Localization.LH_MATCHED_ANGLE_STREAM) == []
    s = Streams(enLhMtchStm=255)
    s.frame(100, 0)
    s.frame(104, 1)  # a full group ending at 125 ms, then no light until its end is 500 ms old
    s.frame(625, 0)
    assert s.packets(Localization.LH_MATCHED_ANGLE_STREAM) == []
    s.frame(629, 1)
    s.frame(651, 0)  # the group opened at 625 goes
    assert [p.group_id for p in s.packets(Localization.LH_MATCHED_ANGLE_STREAM)] == [0, 0]


def test_the_matched_parameter_counts_groups_down_and_tells_the_client_at_zero():
    s = Streams(enLhMtchStm=2)
    for k in range(20):
        s.frame(100 + 13 * k, k % 2)
    groups = s.packets(Localization.LH_MATCHED_ANGLE_STREAM)
    assert [p.group_id for p in groups] == [0, 0, 1, 1]
    assert s.params.by_name("locSrv.enLhMtchStm").get() == 0
    updates = [p for p in s.outbox if p.port == Port.PARAM and p.channel == Param.MISC]
    assert len(updates) == 1 and updates[0].data[0] == Param.MISC_VALUE_UPDATED
    assert updates[0].data[-1] == 0


def test_at_most_four_stations_make_a_group():
    s = Streams(enLhMtchStm=255, minBsLhMtchStm=4)
    s.streams.memory.load({}, {sid: load().system.calibrations[0] for sid in range(6)})
    for k in range(6):
        s.frame(100 + k, k)
    s.frame(140, 0)
    assert [p.station for p in s.packets(Localization.LH_MATCHED_ANGLE_STREAM)] == [0, 1, 2, 3]
    assert {p.group_stations for p in s.packets(Localization.LH_MATCHED_ANGLE_STREAM)} == {4}


def test_the_2021_firmware_has_no_matched_stream_and_its_own_half_floats():
    s = Streams(DATASET_BUILD, enLhAngleStream=1, enLhMtchStm=255)
    for k in range(10):
        s.frame(13 * k, k % 2)
    assert s.packets(Localization.LH_MATCHED_ANGLE_STREAM) == []
    assert len(s.packets(Localization.LH_ANGLE_STREAM)) == 10
    assert s.streams.carry is False and Streams().streams.carry is True


# --- cflib's readers against the mock -----------------------------------------------------------

PLACE, YAW_DEG = (0.3, -0.2, 0.8), 20.0


def still_scene():
    """The packaged room, the Crazyflie standing still in the air, every sweep an exact angle."""
    scene = load()
    spec = {"kind": "stationary", "position": list(PLACE), "yaw_deg": YAW_DEG}
    return replace(scene, motion=Stationary(PLACE, YAW_DEG), motion_spec=spec, noise=Noise(),
                   pulse_processor=IDEAL)


def expected_angles(scene) -> dict[int, np.ndarray]:
    """Per station, ``(sensor, 2)``: the mock's corrected angles at that pose, in LH1 form (its
    raw angles from the true stations, corrected with their calibration), and the same from
    the geometry alone (what correcting undoes: the ideal rays)."""
    system = LighthouseSystem.from_config(scene.system)
    body = Stationary(PLACE, YAW_DEG)
    sensors = np.asarray(PLACE) + SENSOR_POSITIONS_M.astype(float) @ body.attitude_matrix.T
    corrected, ideal = {}, {}
    for sid in scene.system.stations:
        raw = np.stack([measurement.predict(sensors, np.zeros(3), system, sid, sweep,
                                            dtype=np.float64)[0] for sweep in (0, 1)], 1)
        calib = np.broadcast_to(system.calibrations[sid], (4, 2, 7))
        corrected[sid] = lh2_to_lh1(correct(raw.astype(np.float32), calib, LH2))
        local = (sensors - system.origins[sid]) @ system.rotations[sid].astype(float)
        ideal[sid] = np.stack([np.arctan2(local[:, 1], local[:, 0]),
                               np.arctan2(local[:, 2], local[:, 0])], 1)
    return corrected, ideal


def vectors(bs_vectors) -> np.ndarray:
    return np.array([[v.lh_v1_horiz_angle, v.lh_v1_vert_angle] for v in bs_vectors])


@pytest.fixture
def still_mock(tmp_path):
    scene = still_scene()
    with mock_server(tmp_path, scene=scene) as mock:
        with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "cache"))) as scf:
            yield scene, scf


def test_cflibs_readers_receive_both_streams_with_the_mocks_corrected_angles(still_mock):
    scene, scf = still_mock
    corrected, ideal = expected_angles(scene)
    got, done = [], threading.Event()

    def single(station, bs_vectors):
        got.append((station, vectors(bs_vectors)))
        if len(got) >= 20:
            done.set()

    reader = LighthouseSweepAngleReader(scf.cf, single)
    reader.start()
    assert done.wait(30), f"{len(got)} angle-stream packets"
    reader.stop()
    assert set(dict(got)) == set(scene.system.stations)
    for station, angles in got:
        # half-float differences: the other sensors to 2**-11 of a difference of ~0.01 rad
        assert np.allclose(angles, corrected[station], atol=1e-5), station
        assert np.allclose(angles, ideal[station], atol=1e-4), station  # the calibration undone
    assert set_param(scf.cf, "locSrv.enLhAngleStream", 0) == "0"

    averaged, ready = {}, threading.Event()
    average = LighthouseSweepAngleAverageReader(scf.cf, lambda a: (averaged.update(a), ready.set()))
    average.start_angle_collection()
    assert ready.wait(30)
    assert max(count for count, _ in averaged.values()) == average.nr_of_samples_required
    for station, (_, bs_vectors) in averaged.items():
        assert np.allclose(vectors(bs_vectors), corrected[station], atol=1e-5)

    samples, enough = [], threading.Event()
    matched = LighthouseMatchedSweepAngleReader(
        scf.cf, lambda sample: (samples.append(sample), len(samples) >= 3 and enough.set()),
        sample_count=3)
    matched.start(timeout=30)
    assert enough.wait(30), f"{len(samples)} matched samples"
    matched.stop()
    for sample in samples:
        assert sorted(sample.angles_calibrated) == scene.system.stations
        for station, bs_vectors in sample.angles_calibrated.items():
            assert np.allclose(vectors(bs_vectors), corrected[station], atol=1e-5)
