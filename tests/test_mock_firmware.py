"""The mock as any cflib code sees a Crazyflie on firmware 2026.08.

Two ways in: through cflib over UDP (the table of contents, parameters,
memories, power, the supervisor port), and straight into the simulated
Crazyflie on its own clock for flight behaviour, with the packets encoded by
cflib's own ``Commander`` and ``HighLevelCommander``, so nothing waits on the
wall clock.
"""
from __future__ import annotations

import math
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.param import ParamTocElement
from cflib.crazyflie.supervisor import CMD_EMERGENCY_STOP, SUPERVISOR_CH_COMMAND
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort
from cflib.utils.power_switch import PowerSwitch

from lhlink.mock.crazyflie import SimCrazyflie
from lhlink.mock.flight.supervisor import STATE_NAMES
from lhlink.mock.scene import DEFAULT_SCENE, load
from lhlink.mock.server import MockServer
from lhlink.mock.services.log import LogService
from lhlink.mock.variables import Registry
from lhlink.mock.services.link import PROTOCOL_VERSION
from lhlink.protocol import firmware
from lhlink.protocol.crtp import Log, Packet, Port
from support import connected, set_param, step

SHARED_TOC = Path(__file__).resolve().parents[2] / "shared" / "docs" / "firmware-toc.csv"


def wait_for(callback_api, timeout: float = 10.0):
    """Call ``callback_api(cb)`` and return the arguments cflib hands the callback."""
    done, seen = threading.Event(), []

    def cb(*args):
        seen.extend(args)
        done.set()

    callback_api(cb)
    assert done.wait(timeout), "cflib's callback was never called"
    return seen


# the table of contents and the parameter protocol, through cflib
@pytest.mark.skipif(not SHARED_TOC.is_file(), reason="the shared docs' firmware-toc.csv is not here")
def test_the_packaged_table_is_the_shared_firmware_table():
    from importlib import resources
    packaged = resources.files("lhlink.protocol").joinpath("firmware_toc.csv").read_text()
    assert packaged == SHARED_TOC.read_text()


def test_every_name_of_the_firmware_table_is_in_the_toc_cflib_reads(tmp_path):
    with connected(tmp_path) as (_, scf):
        params, logs = scf.cf.param.toc, scf.cf.log.toc
        for entry in firmware.toc("param"):
            element = params.get_element_by_complete_name(entry.full_name)
            assert element is not None, entry.full_name
            assert element.ctype == entry.ctype, entry.full_name
            assert (element.access == ParamTocElement.RO_ACCESS) == entry.read_only, entry.full_name
            assert element.is_persistent() == entry.persistent, entry.full_name
        for entry in firmware.toc("log"):
            element = logs.get_element_by_complete_name(entry.full_name)
            assert element is not None and element.ctype == entry.ctype, entry.full_name
        n_params = sum(len(g) for g in params.toc.values())
        n_logs = sum(len(g) for g in logs.toc.values())
    assert (n_params, n_logs) == (len(firmware.toc("param")), len(firmware.toc("log")))


def test_values_are_the_firmwares_defaults_and_writable_as_flagged(tmp_path):
    with connected(tmp_path) as (mock, scf):
        param = scf.cf.param
        # pid.h (2026.08): PID_PITCH_KD 0.0, PID_PITCH_RATE_KP 250.0; the default estimator is
        # the Kalman filter (2); lighthouse.lh2maxRate is a uint16 of 50 (lighthouse_core.c)
        assert float(param.get_value("pid_rate.pitch_kp")) == 250.0
        assert int(param.get_value("stabilizer.estimator")) == 2
        assert int(param.get_value("lighthouse.lh2maxRate")) == 50
        assert set_param(scf.cf, "stabilizer.estimator", 1) == "1"
        assert set_param(scf.cf, "lighthouse.lh2maxRate", 300) == "300"  # beyond a uint8
        default = wait_for(lambda cb: param.get_default_value("pid_rate.pitch_kp", cb))
        assert default == ["pid_rate.pitch_kp", 250.0]
        with pytest.raises(AttributeError):  # cflib refuses a read-only write itself
            param.set_value("deck.bcLighthouse4", 0)
        assert mock.cf.params.by_name("deck.bcLighthouse4").get() == 1


def until(predicate, timeout: float = 10.0) -> bool:
    """Poll what the mock holds until it is true (cflib gives no answer to wait on)."""
    stop = threading.Event()
    for _ in range(int(timeout / 0.01)):
        if predicate():
            return True
        stop.wait(0.01)
    return predicate()


def test_set_by_name_writes_the_parameter(tmp_path):
    float_type = next(k for k, (ctype, _) in ParamTocElement.types.items() if ctype == "float")
    with connected(tmp_path) as (mock, scf):
        scf.cf.param.set_value_raw("pid_attitude.roll_kp", float_type, 7.5)
        assert until(lambda: mock.cf.params.by_name("pid_attitude.roll_kp").get() == 7.5)


def test_persistent_parameters_outlive_a_restart_of_the_mock(tmp_path):
    with connected(tmp_path) as (_, scf):
        set_param(scf.cf, "activeMarker.front", 7)
        set_param(scf.cf, "pid_attitude.roll_kp", 9.0)  # not persistent: lost at restart
        stored = wait_for(lambda cb: scf.cf.param.persistent_store("activeMarker.front", cb))
        assert stored == ["activeMarker.front", True]
    with connected(tmp_path) as (_, scf):  # the same card folder: the same Crazyflie
        param = scf.cf.param
        assert int(param.get_value("activeMarker.front")) == 7
        assert float(param.get_value("pid_attitude.roll_kp")) == 6.0  # pid.h PID_ROLL_KP
        _, state = wait_for(lambda cb: param.persistent_get_state("activeMarker.front", cb))
        # activeMarkerDeck.c (2026.08): requestedId = {1, 3, 4, 2}, front first
        assert state.is_stored and state.stored_value == 7 and state.default_value == 1
        cleared = wait_for(lambda cb: param.persistent_clear("activeMarker.front", cb))
        assert cleared == ["activeMarker.front", True]
    with connected(tmp_path) as (_, scf):
        assert int(scf.cf.param.get_value("activeMarker.front")) == 1


# memories and power, through cflib
def test_cflib_sees_the_mounted_decks_and_the_memory_tester(tmp_path):
    with connected(tmp_path) as (mock, scf):
        mem = scf.cf.mem
        decks = mem.get_mems(MemoryElement.TYPE_1W)
        names = set()
        for ow in decks:
            wait_for(lambda cb, ow=ow: ow.update(cb))
            names.add(ow.elements["Board name"])
        # the scene's three decks, by their drivers' names (activeMarkerDeck.c names its "bcActiveM")
        assert names == {"bcActiveM", "bcLighthouse4", "bcUSD"}
        tester = mem.get_mems(MemoryElement.TYPE_MEMORY_TESTER)
        assert len(tester) == 1
        set_param(scf.cf, "memTst.resetW", 1)
        wait_for(lambda cb: tester[0].write_data(5, 1000, cb))
        assert mock.cf.logvars.by_name("memTst.errCntW").get() == 0  # cflib writes the test pattern
        eeprom = mem.get_mems(MemoryElement.TYPE_I2C)
        assert len(eeprom) == 1
        wait_for(lambda cb: eeprom[0].update(cb))
        assert eeprom[0].elements["radio_channel"] == 80
        assert eeprom[0].elements["radio_address"] == 0xE7E7E7E7E7


def test_power_switch_reboots_volatile_state_and_keeps_the_persisted(tmp_path):
    card = tmp_path / "card"
    with MockServer(port=0, card=card) as mock:
        mock.cf.set_param("pid_attitude.roll_kp", 9.0)
        mock.cf.set_param("activeMarker.front", 7)
        mock.cf.storage.store("prm/activeMarker.front", bytes([7]))
        switch = PowerSwitch(mock.uri)
        switch.stm_power_down()
        switch.close()
        assert mock.cf.power == "stm off"
        switch = PowerSwitch(mock.uri)
        switch.stm_power_up()
        switch.close()
        with mock.lock:
            mock.cf.advance(mock.cf.t + 2.0)  # the boot, without waiting for it
        assert mock.cf.power == "on"
        assert mock.cf.params.by_name("pid_attitude.roll_kp").get() == pytest.approx(6.0)
        assert mock.cf.params.by_name("activeMarker.front").get() == 7


# flight, on the simulated Crazyflie's own clock
class Wire:
    """What cflib's commanders send, handed to the simulated Crazyflie as the link would."""

    def __init__(self, cf: SimCrazyflie):
        self.cf = cf
        self.platform = self  # the commanders ask the protocol version to choose an encoding

    def get_protocol_version(self) -> int:
        return PROTOCOL_VERSION

    def send_packet(self, pk) -> None:
        self.cf.handle(Packet.from_bytes(bytes([pk.header]) + bytes(pk.data)))


@pytest.fixture
def sim(tmp_path):
    (tmp_path / "card").mkdir()
    cf = SimCrazyflie(load(DEFAULT_SCENE), tmp_path / "card")
    cf.advance(1.0)
    return cf


def z(cf: SimCrazyflie) -> float:
    return cf.body.state.position[2]


def test_hover_setpoints_fly_and_their_timeout_levels_then_cuts_and_locks(sim):
    commander = Commander(Wire(sim))
    supervisor = sim.stabilizer.supervisor
    step(sim, 4.0, each=lambda: commander.send_hover_setpoint(0, 0, 0, 0.5))
    assert z(sim) == pytest.approx(0.5, abs=0.05) and supervisor.is_flying
    roll, pitch = (sim.logvars.by_name(f"stabilizer.{a}").get() for a in ("roll", "pitch"))
    assert roll != 0.0 and pitch != 0.0  # noisy attitude, as a real IMU reads
    assert abs(sim.logvars.by_name("motor.m1").get() - 36000) < 12000  # near hover thrust
    step(sim, 0.3)  # under 500 ms without setpoints: the last one holds
    assert z(sim) == pytest.approx(0.5, abs=0.05)
    step(sim, 3.0)  # no setpoint for 2 s: the motors stop and the supervisor locks
    assert z(sim) == 0.0 and not any(sim.stabilizer.motors)
    assert not supervisor.can_fly and STATE_NAMES[supervisor.state] == "Locked"


def test_velocity_and_position_setpoints_move_the_body(sim):
    commander = Commander(Wire(sim))
    step(sim, 3.0, each=lambda: commander.send_position_setpoint(0.1, -0.2, 0.6, 0))
    assert sim.body.state.position == pytest.approx([0.1, -0.2, 0.6], abs=0.05)
    step(sim, 2.0, each=lambda: commander.send_velocity_world_setpoint(0.3, 0.0, 0.0, 0))
    assert sim.body.state.position[0] == pytest.approx(0.1 + 0.6, abs=0.15)
    commander.send_stop_setpoint()
    step(sim, 2.0)
    assert z(sim) == 0.0


def test_emergency_stop_locks_and_a_hard_fall_tumbles(sim):
    hl = HighLevelCommander(Wire(sim))
    supervisor = sim.stabilizer.supervisor
    hl.takeoff(1.5, 2.0)
    step(sim, 3.0)
    assert z(sim) > 1.4 and supervisor.is_flying
    stop = CRTPPacket()
    stop.set_header(CRTPPort.SUPERVISOR, SUPERVISOR_CH_COMMAND)
    stop.data = (CMD_EMERGENCY_STOP,)
    Wire(sim).send_packet(stop)
    step(sim, 2.0)
    assert z(sim) == 0.0 and supervisor.tumbled  # 1.5 m of free fall tips it over
    assert not supervisor.can_fly and not supervisor.request_arming(True)


def test_high_level_group_mask_and_uploaded_trajectory(sim):
    hl = HighLevelCommander(Wire(sim))
    hl.takeoff(0.5, 2.0, group_mask=0b10)  # not this Crazyflie's group (group 0 holds all)
    step(sim, 1.0)
    assert z(sim) == 0.0
    hl.takeoff(0.5, 2.0)
    step(sim, 3.0)
    # a straight 1 m line along x in 2 s, as one poly4d piece (x = t/2), written to memory
    start = list(sim.body.state.position)
    sim.memories.of_type(0x12)[1].write(0, piece_bytes(duration=2.0, x=[start[0], 0.5],
                                                        y=[start[1]], z=[0.5]))
    hl.define_trajectory(3, 0, 1)
    hl.start_trajectory(3, time_scale=1.0)
    step(sim, 1.0)
    # halfway, a ramp's following error behind: the PID controller has no velocity feedforward
    # in position mode (position_controller_pid.c), so it lags v / kp = 0.5 / 2 m
    assert sim.body.state.position[0] - start[0] == pytest.approx(0.5 - 0.25, abs=0.05)
    step(sim, 3.0)
    assert sim.body.state.position[0] == pytest.approx(start[0] + 1.0, abs=0.05)
    hl.start_trajectory(3, time_scale=2.0, relative_position=True, reversed=True)  # back, half as fast
    step(sim, 2.0)
    assert 0.2 < sim.body.state.position[0] - start[0] < 0.8
    step(sim, 5.0)
    assert sim.body.state.position[0] == pytest.approx(start[0], abs=0.05)


def piece_bytes(duration: float, x, y, z, yaw=(0.0,)) -> bytes:
    """One poly4d piece as cflib's TrajectoryMemory writes it: 4 x 8 float32 coefficients, then duration."""
    import struct

    def coefficients(c):
        return list(c) + [0.0] * (8 - len(c))
    return struct.pack("<32ff", *coefficients(x), *coefficients(y), *coefficients(z), *coefficients(yaw),
                       duration)


def test_the_console_greets_the_first_client_of_each_boot(sim):
    first = sim.handle(Packet.from_bytes(bytes([0x2C, 0x00, 0x00])))  # a TOC request on the param port
    console = b"".join(p.data for p in first if p.port == 0).decode()
    assert "Crazyflie 2.1 is up and running" in console and "Build 2026.08" in console
    again = sim.handle(Packet.from_bytes(bytes([0x2C, 0x00, 0x00])))
    assert not [p for p in again if p.port == 0]
    assert math.isfinite(sim.t)


@settings(max_examples=60, deadline=None)
@given(offset_ms=st.floats(0, 10_000), drift_ppm=st.floats(-500, 500), period=st.integers(1, 20))
def test_log_blocks_are_stamped_whole_periods_apart_whatever_the_ticks_phase(offset_ms, drift_ppm, period):
    """log.c runs a block on a timer of the Crazyflie's millisecond ticks: its samples are whole
    periods apart on that clock, however the simulation's 5 ms ticks fall against it."""
    service = LogService(Registry("log"))
    service.handle(Packet(Port.LOGGING, Log.SETTINGS, bytes([Log.CREATE_BLOCK, 7])))
    service.handle(Packet(Port.LOGGING, Log.SETTINGS, bytes([Log.START, 7, period])))
    stamps = []
    for k in range(1000):
        for pk in service.tick(offset_ms + k * 5.0 * (1 + drift_ppm * 1e-6)):
            stamps.append(int.from_bytes(pk.data[1:4], "little"))
    gaps = {b - a for a, b in zip(stamps, stamps[1:])}
    assert len(stamps) >= 25 and gaps == {max(period * 10, 10)}
