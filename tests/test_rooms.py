"""Rooms with more stations: a scene's ``max_n_bs`` (the firmware's
``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``), the packaged four-station room, and geometry upload,
download and persistence for every station, through cflib and ``lhlink geometry``."""
from __future__ import annotations

import json
import struct
import threading
from dataclasses import replace

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.mem import LighthouseBsCalibration, LighthouseBsGeometry, LighthouseMemHelper
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.localization import LighthouseConfigWriter

from lhlink.estimate import registry
from lhlink.estimate.frames import CYCLE_PERIODS, TICKS_PER_S
from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.scene import DEFAULT_SCENE, SCENES, SceneError, find, load, packaged, standing
from lhlink.protocol import system_config
from lhlink.protocol.firmware import DATASET_BUILD
from lhlink.protocol.crtp import Localization, Packet, Port
from lhlink.protocol.lighthouse_mem import (CALIBRATION_SIZE, GEOMETRY_SIZE, calibration_address,
                                            geometry_address, memory_size, stations_of)
from support import mock_server, ring_config, run

ROOM = "four-stations"


def scene_of(system: system_config.SystemConfig, max_n_bs: int, **settings):
    """The packaged scene in the room ``system``, built for ``max_n_bs`` stations, ideal sweeps
    (every station's light used: what the tests here are about)."""
    return replace(load(DEFAULT_SCENE), system=system, max_n_bs=max_n_bs,
                   pulse_processor=registry.IDEAL, **settings)


def bits(n: int) -> int:
    return (1 << n) - 1


# --- max_n_bs: what the build's station count changes -----------------------------------------

@pytest.mark.parametrize("n", [2, 4, 10, 16])
def test_max_n_bs_sizes_the_lighthouse_memory_and_bs_available(tmp_path, n):
    cf = SimCrazyflie(scene_of(ring_config(n), n), tmp_path)
    memory = cf.lighthouse_memory
    assert memory.size == memory_size(n) == 0x1000 + 61 * n and stations_of(memory.size) == n
    assert memory.read(geometry_address(n - 1), GEOMETRY_SIZE) is not None
    assert memory.read(calibration_address(n - 1), CALIBRATION_SIZE) is not None
    if n < 16:  # past the build's stations: the firmware's handler refuses (cflib: "not supported")
        assert memory.read(geometry_address(n), GEOMETRY_SIZE) is None
        assert memory.read(calibration_address(n), CALIBRATION_SIZE) is None
        assert not memory.write(geometry_address(n), bytes(GEOMETRY_SIZE))
    assert cf.params.by_name("lighthouse.bsAvailable").get() == bits(n)
    assert cf.logvars.by_name("lighthouse.bsAvailable").get() == bits(n)
    assert cf.lighthouse.valid_bitmaps() == (bits(n), bits(n))  # the scene's stations preloaded
    warned = "ASSERT(baseStation <= 9)" in cf._boot_console  # lighthouse_storage.c, > 10 stations
    assert warned == (n > 10)


def test_a_station_past_max_n_bs_sweeps_the_deck_unused(tmp_path):
    """Four stations in the room, a build for two: the Crazyflie knows, receives and estimates
    with stations 0 and 1 only, and a persist request for all sixteen stores those two and
    succeeds (lhPersistDataWorker's loop ends at the build's count)."""
    room = load(ROOM).system
    cf = SimCrazyflie(scene_of(room, 2, firmware=DATASET_BUILD), tmp_path)  # its deck's path
    cf.set_param("lighthouse.method", 0)
    estimates = []
    cf.lighthouse.on_estimate = lambda p, d: estimates.append(p)
    cf.advance(1.0)
    assert cf.lighthouse.valid_bitmaps() == (0b11, 0b11) and cf.lighthouse.received == 0b11
    assert cf.lighthouse.status == 2 and len(estimates) > 40
    assert np.abs(np.median(estimates, axis=0) - cf.pose(cf.t)).max() < 1e-3
    request = Packet(Port.LOCALIZATION, Localization.GENERIC,
                     struct.pack("<BHH", Localization.LH_PERSIST_DATA, 0xFFFF, 0xFFFF))
    answer = cf.handle(request)
    assert answer[-1].data == bytes([Localization.LH_PERSIST_DATA, 1])
    assert cf.storage.keys("lh/geo/") == ["lh/geo/0", "lh/geo/1"]


def test_every_channel_sweeps_at_its_rotor_rate(tmp_path):
    """Sixteen stations, each at its channel's rate (pulse_processor_v2.c CYCLE_PERIODS: 50.05
    revolutions a second on channel 1 to 54.1 on channel 16)."""
    cf = SimCrazyflie(scene_of(ring_config(16), 16, firmware=DATASET_BUILD), tmp_path)
    counts = np.zeros(16, int)
    feed = cf.lighthouse.feed

    def counted(t_us, station, raw, *args, **kwargs):
        counts[station] += 1
        return feed(t_us, station, raw, *args, **kwargs)
    cf.lighthouse.feed = counted
    cf.advance(4.0)
    rates = TICKS_PER_S / np.array(CYCLE_PERIODS)
    start = 0.0037 * np.arange(16)  # each station's first sweep
    assert np.all(np.abs(counts - np.floor((4.0 - start) * rates + 1)) <= 1)  # 201 ... 214
    assert cf.lighthouse.received == bits(16)


def test_a_reboot_loads_the_persisted_stations_the_build_keeps(tmp_path):
    """Persisted by a sixteen-station build, booted as a four-station one on the same storage:
    the four it keeps come back from flash (lighthouseStorageInitialize*FromStorage), the rest
    are not read."""
    room = ring_config(16)
    big = SimCrazyflie(scene_of(room, 16), tmp_path / "card", tmp_path / "state")
    big.handle(Packet(Port.LOCALIZATION, Localization.GENERIC,
                      struct.pack("<BHH", Localization.LH_PERSIST_DATA, 0xFFFF, 0xFFFF)))
    assert len(big.storage.keys("lh/geo/")) == 16
    small = SimCrazyflie(scene_of(ring_config(3, seed=9), 4, preload_geometry=False),
                         tmp_path / "card", tmp_path / "state")
    kept = [room.geometries[s].to_bytes() for s in range(4)] + \
        [room.calibrations[s].to_bytes() for s in range(4)]

    def memory():
        return [r.to_bytes() for r in small.lighthouse_memory.geometries] + \
            [r.to_bytes() for r in small.lighthouse_memory.calibrations]
    assert memory() == kept
    small._reboot()
    small.advance(small.t + 2.0)  # the boot's silence, then a new boot from the same storage
    assert small.power == "on" and memory() == kept


# --- the packaged four-station room -------------------------------------------------------------

def test_packaged_scenes_are_found_by_name():
    assert {"default", ROOM} <= set(packaged())
    assert find(ROOM) == find(f"{ROOM}.yaml") == SCENES / f"{ROOM}.yaml"
    assert find(DEFAULT_SCENE) == DEFAULT_SCENE
    with pytest.raises(SceneError, match="no-such-room: no such scene file, nor a packaged scene"):
        find("no-such-room")
    with pytest.raises(SceneError, match="no such scene file"):
        find(f"elsewhere/{ROOM}")  # a path is a path: only a bare name means a packaged scene
    over = load(ROOM, {"max_n_bs": 16, "pulse_processor": "ideal"})  # as if written in the file
    assert over.max_n_bs == 16 and over.pulse_processor == registry.IDEAL
    with pytest.raises(SceneError, match="four-stations.yaml: max_n_bs 17: the firmware's"):
        load(ROOM, {"max_n_bs": 17})


def test_the_four_station_room_has_a_station_high_in_each_corner_looking_at_the_centre():
    scene = load(ROOM)
    system = scene.system
    assert scene.max_n_bs == 4 and system.stations == [0, 1, 2, 3] and system.system_type == 2
    corners = set()
    for geo in system.geometries.values():
        x, y, z = geo.origin
        assert 2.0 < abs(x) < 3.0 and 2.0 < abs(y) < 3.0 and 2.5 <= z <= 3.0  # outside 4 x 4 m
        corners.add((np.sign(x), np.sign(y)))
        forward = geo.rotation[:, 0]
        down = np.degrees(np.arcsin(-forward[2]))
        assert 30 < down < 45
        to_centre = -geo.origin[:2] / np.linalg.norm(geo.origin[:2])
        assert np.degrees(np.arccos(forward[:2] @ to_centre / np.linalg.norm(forward[:2]))) < 10
    assert len(corners) == 4
    uids = [c.uid for c in system.calibrations.values()]
    assert len(set(uids)) == 4
    for cal in system.calibrations.values():  # as LH2 factory calibrations are
        assert cal.sweeps[0].phase == 0.0 and abs(cal.sweeps[1].phase) < 0.02
        assert cal.sweeps[0].tilt < 0 < cal.sweeps[1].tilt
        assert all(abs(s.curve) < 0.5 and abs(s.gibmag) < 0.02 and -0.5 < s.ogeemag < 0
                   for s in cal.sweeps)


POINTS = [(0.0, 0.0, 0.0), (0.0, 0.0, 1.2), (1.8, 1.8, 0.1), (-1.8, 1.8, 1.8), (1.8, -1.8, 1.0),
          (-1.8, -1.8, 0.1), (0.0, 1.9, 1.9)]


@pytest.mark.parametrize("point", POINTS, ids=[str(p) for p in POINTS])
def test_the_four_station_rooms_crossing_beam_is_within_a_millimetre_throughout(tmp_path, point):
    """The room's crossing beam (lighthouse.method 0, every station's sweeps: ideal level, the
    measured sweep noise) at the middle, the corners low and high, and a wall: within a
    millimetre of the truth, from all four stations."""
    scene = standing(load(ROOM).system, point, 20.0, pulse_processor=registry.IDEAL)
    assert scene.max_n_bs == 4
    cf = SimCrazyflie(scene, tmp_path)
    cf.set_param("lighthouse.method", 0)
    estimates = []
    cf.lighthouse.on_estimate = lambda p, d: estimates.append(p)
    cf.advance(1.2)
    assert cf.lighthouse.received == 0b1111 and len(estimates) > 60
    errors = np.linalg.norm(np.array(estimates) - np.array(point), axis=1)
    assert np.median(errors) < 1e-3 and np.percentile(errors, 95) < 2e-3


# --- upload, download, persistence: cflib and lhlink geometry ----------------------------------

def _wait(start, timeout_s: float = 60.0):
    done, result = threading.Event(), {}

    def finished(value):
        result["value"] = value
        done.set()
    start(finished)
    assert done.wait(timeout_s), "no answer from the mock"
    return result["value"]


def _as_cflib(room: system_config.SystemConfig):
    geos, calibs = {}, {}
    for sid, g in room.geometries.items():
        geos[sid] = LighthouseBsGeometry()
        geos[sid].set_from_mem_data(g.to_bytes())
    for sid, c in room.calibrations.items():
        calibs[sid] = LighthouseBsCalibration()
        calibs[sid].set_from_mem_data(c.to_bytes())
    return geos, calibs


def _read_all(scf) -> tuple[dict, dict]:
    helper = LighthouseMemHelper(scf.cf)
    geos = _wait(helper.read_all_geos)
    calibs = _wait(helper.read_all_calibs)
    return geos, calibs


def _same(room: system_config.SystemConfig, geos: dict, calibs: dict) -> bool:
    expected = _as_cflib(room)
    return all(geos[s].valid and geos[s].origin == expected[0][s].origin and
               geos[s].rotation_matrix == expected[0][s].rotation_matrix and
               calibs[s].valid and calibs[s].uid == expected[1][s].uid and
               calibs[s].sweeps[1].curve == expected[1][s].sweeps[1].curve for s in room.stations)


@pytest.mark.parametrize("n", [4, 16])
def test_cflib_writes_persists_and_reads_back_every_station(tmp_path, monkeypatch, n):
    """cflib's LighthouseConfigWriter (told the build's station count) writes and persists all
    ``n`` stations, LighthouseMemHelper reads them back, and a mock started again on the same
    storage (a power cycle) holds them all."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    room = ring_config(n)
    scene = scene_of(room, n, preload_geometry=False)
    geos, calibs = _as_cflib(room)
    with mock_server(tmp_path, scene=scene) as mock:
        with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "toc"))) as scf:
            writer = LighthouseConfigWriter(scf.cf, nr_of_base_stations=n)
            assert _wait(lambda cb: writer.write_and_store_config(cb, geos=geos, calibs=calibs))
            assert sorted(_read_all(scf)[0]) == list(range(n))
            assert _same(room, *_read_all(scf))
        assert mock.cf.persisted[-1] == (bits(n), bits(n))
    with mock_server(tmp_path, scene=scene) as again:
        assert again.cf.lighthouse.valid_bitmaps() == (bits(n), bits(n))
        with SyncCrazyflie(again.uri, cf=Crazyflie(rw_cache=str(tmp_path / "toc"))) as scf:
            assert _same(room, *_read_all(scf))


def test_cflib_writer_told_sixteen_stations_fails_on_a_four_station_build(tmp_path, monkeypatch):
    """Its default pads to sixteen stations: the firmware refuses the writes past its four, so
    the writer reports failure, though the four it keeps are written and persisted."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    room = load(ROOM).system
    geos, calibs = _as_cflib(room)
    with mock_server(tmp_path, scene=scene_of(room, 4, preload_geometry=False)) as mock:
        with SyncCrazyflie(mock.uri, cf=Crazyflie(rw_cache=str(tmp_path / "toc"))) as scf:
            writer = LighthouseConfigWriter(scf.cf)
            assert _wait(lambda cb: writer.write_and_store_config(cb, geos=geos, calibs=calibs)) \
                is False
            read = _read_all(scf)
            assert sorted(read[0]) == [0, 1, 2, 3] and _same(room, *read)
        assert mock.cf.persisted[-1] == (0xFFFF, 0xFFFF)
        assert mock.cf.storage.keys("lh/cal/") == [f"lh/cal/{s}" for s in range(4)]


@pytest.mark.parametrize("n", [4, 16])
def test_geometry_upload_download_verify_every_station(tmp_path, capsys, monkeypatch, n):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    room = ring_config(n)
    config = tmp_path / "room.yaml"
    system_config.dump(room, config)
    scene = scene_of(room, n, preload_geometry=False)
    with mock_server(tmp_path, scene=scene) as mock:
        code, out, err = run(capsys, "geometry", "upload", mock.uri, config, "--persist", "--json")
        result = json.loads(out)
        assert code == 0 and not err and result["persisted"] is True
        assert result["geometries"] == result["calibrations"] == list(range(n))
        assert result["received"] == list(range(n))
        assert run(capsys, "geometry", "verify", mock.uri, config)[:2] == (
            0, f"{mock.uri}: LH2, geometry of stations {list(range(n))}, calibration of "
               f"{list(range(n))} as in {config}\n")
        down = tmp_path / "down.yaml"
        assert run(capsys, "geometry", "download", mock.uri, "-o", down)[0] == 0
        assert down.read_text() == config.read_text()
        moved = ring_config(n, radius_m=3.5)
        moved_file = tmp_path / "moved.yaml"
        system_config.dump(system_config.SystemConfig(2, {n - 1: moved.geometries[n - 1]},
                                                      {n - 1: room.calibrations[n - 1]}), moved_file)
        assert run(capsys, "geometry", "upload", mock.uri, moved_file)[0] == 0  # not persisted
        code, out, _ = run(capsys, "geometry", "verify", mock.uri, config)
        assert code == 1 and out == f"{mock.uri}: geometry of station {n - 1} differs from {config}\n"
    with mock_server(tmp_path, scene=scene) as again:  # power cycled: what was persisted
        assert run(capsys, "geometry", "verify", again.uri, config)[0] == 0


def test_uploading_more_stations_than_the_build_keeps_is_refused_before_writing(
        tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    config = tmp_path / "sixteen.yaml"
    system_config.dump(ring_config(16), config)
    with mock_server(tmp_path, scene=load(ROOM)) as mock:
        before = list(mock.cf.lighthouse_memory.geometries)
        code, out, err = run(capsys, "geometry", "upload", mock.uri, config)
        assert code == 2 and not out and err.count("\n") == 1
        assert (f"{mock.uri}: its firmware keeps stations 0-3 (CONFIG_DECK_LIGHTHOUSE_MAX_N_BS 4); "
                "the file has stations 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15") in err
        assert mock.cf.lighthouse_memory.geometries == before
