"""The simulated Crazyflie: parameters, log variables, memories, decks and motion on one clock.

``advance(t)`` moves simulated time forward, firing every scheduled thing
(station frames, motion-capture frames, uSD sampling, log blocks) in time
order, so a run is deterministic for a seed whatever drives the clock: the
UDP server in real time, or a test as fast as it can.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from lhlink.protocol.crtp import HighLevel, Localization, Packet, Port

from .decks.lighthouse import LighthouseDeck
from .decks.usd import UsdDeck
from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import recording

from .memories import LighthouseMemory, MocapMemory, UsdMemory
from ..estimate.ekf import Ekf, EkfParams, OutlierFilter
from ..estimate.ekf_replay import SENSOR_BODY, ekf_models
from ..estimate.constants import GRAVITY
from .motion import Flight, accelerometer_g
from .scene import MocapRecorder, Scene
from .services import link, param
from .services.log import LogService
from .services.mem import MemoryService
from .variables import Registry

TICK_S = 0.005
"""uSD draining, log blocks and status updates run on this tick; sweeps and mocap frames at their own times."""
BOOT_CLOCK_S = 5.0  # the Crazyflie clock reads this at simulated time 0
FLIGHT_DRAIN_V_PER_S = 0.004
EKF_PREDICT_S = 0.010


class SimCrazyflie:
    def __init__(self, scene: Scene, card: Path):
        self.scene = scene
        self.rng = np.random.default_rng(scene.seed)
        self.t = 0.0
        self.outbox: list[Packet] = []
        self.motion = scene.motion
        self.estimate = np.zeros(3)  # the estimator starts at kalman.initialX/Y/Z
        self.delta = 0.0
        self.led = {"mode": 0, "front": 100, "back": 100, "left": 100, "right": 100}
        self.kalman = {"reset": 0, "x": 0.0, "y": 0.0, "z": 0.0}
        self.persisted: list[tuple[int, int]] = []
        self.flight_s = 0.0
        self.params = Registry("param")
        self.logvars = Registry("log")
        self.lighthouse_memory = LighthouseMemory()
        if scene.preload_geometry:
            self.lighthouse_memory.load(scene.system.geometries, scene.system.calibrations)
        self.usd = UsdDeck(card, self.logvars, self.console)
        self.lighthouse = LighthouseDeck(scene.system, self.lighthouse_memory, scene.noise,
                                         self.rng, self._emit, self._on_estimate)
        self.mocap = MocapRecorder(scene.mocap, self.rng)
        self.mocap_recordings: dict[str, object] = {}
        self._mocap_written: set[Path] = set()
        self._logs_before_leds = 0
        self.mocap_memory = MocapMemory()
        self.memories = MemoryService([self.lighthouse_memory, UsdMemory(self.usd), self.mocap_memory])
        self.log = LogService(self.logvars)
        self._register()
        self._next_tick = 0.0
        self._ekf, self._ekf_gates, self._since_predict = Ekf(), {}, 0.0
        self._models, self._models_for = {}, None

    # clocks and truth
    def cf_us(self, t_s: float) -> int:
        return int(round((t_s + BOOT_CLOCK_S) * (1 + self.scene.clock_drift_ppm * 1e-6) * 1e6))

    def pose(self, t_s: float) -> np.ndarray:
        return self.motion.position(t_s)

    def console(self, text: str) -> None:
        self.outbox.extend(link.console_lines(text))

    # simulation
    def advance(self, t_end: float) -> None:
        while True:
            t_lh, t_mc = self.lighthouse.next_time(), self.mocap.next_time()
            t_next = min(t_lh, t_mc, self._next_tick)
            if t_next > t_end:
                break
            self.t = t_next
            if t_next == t_lh:
                self.lighthouse.fire(t_next, self.cf_us, self.pose)
            elif t_next == t_mc:
                self.mocap.fire(t_next, self.pose)
            else:
                self._tick(t_next)
        self.t = max(self.t, t_end)

    def _tick(self, t: float) -> None:
        now_us = self.cf_us(t)
        self._ekf_tick(t)
        self.lighthouse.update_status(t)
        if isinstance(self.motion, Flight) and self.motion.flying:
            self.flight_s += TICK_S
        self.usd.advance(now_us, TICK_S)
        self.outbox.extend(self.log.tick(now_us / 1000))
        self._next_tick = t + TICK_S

    # the EKF, for lighthouse.method 1: the offline replay's filter, run live
    def _ekf_tick(self, t: float) -> None:
        if self.lighthouse.method != 1:
            return
        ekf = self._ekf
        ekf.add_process_noise(int(round(TICK_S * 1000)))
        self._since_predict += TICK_S
        if self._since_predict >= EKF_PREDICT_S - 1e-9:
            acc = accelerometer_g(self.motion.acceleration(t)) * GRAVITY
            gyro = np.radians(self.rng.normal(0, self.scene.gyro_std_dps, 3)) \
                if self.scene.gyro_std_dps else np.zeros(3)
            flying = isinstance(self.motion, Flight) and self.motion.flying
            ekf.predict(acc, gyro, self._since_predict, flying)
            self._since_predict = 0.0
        ekf.finalize()
        self.estimate = ekf.position.astype(float)

    def _ekf_sweep(self, t_ms: float, station: int, sensor: int, sweep: int, raw: float) -> None:
        models = self._ekf_models()
        if (station, sweep) not in models:
            return
        origin, rot, model, tilt = models[station, sweep]
        std = self._ekf.params.sweep_std_lh1 if self.lighthouse.system_type == 1 \
            else self._ekf.params.sweep_std_lh2
        gate = self._ekf_gates.setdefault(station, OutlierFilter())
        self._ekf.update_sweep(SENSOR_BODY[sensor], origin, rot, model, tilt, raw, std,
                               gate, t_ms)

    def _ekf_models(self):
        onboard = self.lighthouse.onboard()
        if self._models_for is not onboard:
            self._models = ekf_models(onboard)
            self._models_for = onboard
        return self._models

    def _emit(self, event: str, t_us: int, payload) -> None:
        self.usd.event(event, t_us, payload)

    def _on_estimate(self, position: np.ndarray, delta: float) -> None:
        self.estimate, self.delta = position, delta

    def set_param(self, name: str, value) -> None:
        """Write a parameter as a client's write request would (read-only ones refuse)."""
        var = self.params.by_name(name)
        if var is None or var.read_only:
            raise KeyError(f"no writable parameter {name}")
        var.set(value)

    # requests from the link
    def handle(self, pk: Packet) -> list[Packet]:
        if pk.port == Port.LINKCTRL:
            return link.handle_linkctrl(pk)
        if pk.port == Port.PLATFORM:
            return link.handle_platform(pk)
        if pk.port == Port.PARAM:
            return param.handle(self.params, pk)
        if pk.port == Port.LOGGING:
            return self.log.handle(pk)
        if pk.port == Port.MEM:
            return self.memories.handle(pk)
        if pk.port == Port.LOCALIZATION:
            return self._localization(pk)
        if pk.port == Port.SETPOINT_HL:
            self._high_level(pk)
        return []

    def _localization(self, pk: Packet) -> list[Packet]:
        if pk.channel == Localization.GENERIC and len(pk.data) >= 5 \
                and pk.data[0] == Localization.LH_PERSIST_DATA:
            geo, cal = struct.unpack_from("<HH", pk.data, 1)
            self.persisted.append((geo, cal))
            return [Packet(Port.LOCALIZATION, Localization.GENERIC,
                           bytes([Localization.LH_PERSIST_DATA, 1]))]
        return []

    def _high_level(self, pk: Packet) -> None:
        if not isinstance(self.motion, Flight) or not pk.data:
            return
        d, t = pk.data, self.t
        try:
            if d[0] == HighLevel.TAKEOFF_2:
                _, _, height, _, _, duration = struct.unpack_from("<BBff?f", d)
                self.motion.takeoff(t, height, duration)
            elif d[0] == HighLevel.LAND_2:
                _, _, height, _, _, duration = struct.unpack_from("<BBff?f", d)
                self.motion.land(t, height, duration)
            elif d[0] == HighLevel.STOP:
                self.motion.stop(t)
            elif d[0] in (HighLevel.GO_TO, HighLevel.GO_TO_2):
                fmt = "<BBBfffff" if d[0] == HighLevel.GO_TO else "<BBBBfffff"
                values = struct.unpack_from(fmt, d)
                relative, (x, y, z, _, duration) = values[2], values[-5:]
                target = np.array([x, y, z]) + (self.pose(t) if relative else 0)
                self.motion.go_to(t, target, duration)
        except struct.error:
            self.console("HL: malformed command ignored\n")

    # the parameters and log variables a recording session uses, and the usual system ones
    def _register(self) -> None:
        p, lv = self.params.add, self.logvars.add
        for name in ("bcUSD", "bcLighthouse4", "bcActiveMarker"):
            p("deck", name, "uint8_t", lambda: 1)
        p("firmware", "revision0", "uint32_t", lambda: 0x6C686C6B)
        p("firmware", "revision1", "uint16_t", lambda: 0)
        p("firmware", "modified", "uint8_t", lambda: 0)
        p("cpu", "flash", "uint16_t", lambda: 1024)
        for i in range(3):
            p("cpu", f"id{i}", "uint32_t", lambda i=i: 0x1000 + i)
        p("usd", "canLog", "uint8_t", lambda: int(self.usd.can_log))
        p("usd", "logging", "uint8_t", lambda: int(self.usd.logging),
          lambda v: self.usd.set_logging(int(v), self.cf_us(self.t)))
        for name in ("front", "back", "left", "right"):
            p("activeMarker", name, "uint8_t", lambda n=name: self.led[n],
              lambda v, n=name: self.led.__setitem__(n, int(v)))
        p("activeMarker", "mode", "uint8_t", lambda: self.led["mode"], self._set_led_mode)
        p("lighthouse", "method", "uint8_t", lambda: self.lighthouse.method, self._set_method)
        p("lighthouse", "systemType", "uint8_t", lambda: self.lighthouse.system_type,
          self._set_system_type)
        p("lighthouse", "lh2maxRate", "uint8_t", lambda: 50)
        p("kalman", "resetEstimation", "uint8_t", lambda: self.kalman["reset"], self._reset_estimation)
        for axis in "xyz":
            p("kalman", f"initial{axis.upper()}", "float", lambda a=axis: self.kalman[a],
              lambda v, a=axis: self.kalman.__setitem__(a, float(v)))
        p("stabilizer", "estimator", "uint8_t", lambda: 2)
        p("commander", "enHighLevel", "uint8_t", lambda: 1)
        for i, axis in enumerate("xyz"):
            lv("stateEstimate", axis, "float", lambda i=i: float(self.estimate[i]))
        lv("lighthouse", "status", "uint8_t", lambda: self.lighthouse.status)
        lv("lighthouse", "bsGeoVal", "uint16_t", lambda: self.lighthouse.valid_bitmaps()[0])
        lv("lighthouse", "bsCalVal", "uint16_t", lambda: self.lighthouse.valid_bitmaps()[1])
        lv("lighthouse", "delta", "float", lambda: self.delta)
        lv("pm", "vbat", "float", self._vbat)
        for i, axis in enumerate("xyz"):
            lv("gyro", axis, "float",
               lambda: float(self.rng.normal(0, self.scene.gyro_std_dps)))
            lv("acc", axis, "float", lambda i=i: float(
                accelerometer_g(self.motion.acceleration(self.t))[i]
                + self.rng.normal(0, self.scene.acc_std_g)))
        for name in ("roll", "pitch", "yaw"):
            lv("stabilizer", name, "float", lambda: 0.0)

    def _vbat(self) -> float:
        return self.scene.battery_v - FLIGHT_DRAIN_V_PER_S * self.flight_s

    def _set_led_mode(self, value) -> None:
        value = int(value)
        if value != self.led["mode"]:
            self.led["mode"] = value
            self._emit("activeMarkerModeChanged", self.cf_us(self.t), (value,))
            self.mocap.leds(value != 0, self.t)
            if value:
                # the logs that the room's recording will pair with: the open one, and later ones
                self._logs_before_leds = len(self.usd.opened) - int(self.usd.logging)
                return
            track = self.mocap.recording()
            if track is not None:
                self.mocap_memory.data = mocap_format.dumps(track)
                self._save_mocap(track)

    def _save_mocap(self, track) -> None:
        """Beside the log recorded while the LEDs were lit, as ``mocapNN.npy`` with its number.

        Without such a log there is nothing to pair it with (it stays in the
        mock-only memory); a file this mock did not write itself is never replaced.
        """
        logs = self.usd.opened[self._logs_before_leds:]
        if not logs:
            self.console("mocap: no log was recorded while the LEDs were lit; not saved\n")
            return
        name = logs[-1]
        self.mocap_recordings[name] = track
        path = self.usd.card / recording.mocap_name(recording.number_of(name))
        if path.exists() and path not in self._mocap_written:
            self.console(f"mocap: {path.name} exists on the card; not replaced\n")
            return
        path.write_bytes(self.mocap_memory.data)
        self._mocap_written.add(path)

    def _set_method(self, value) -> None:
        self.lighthouse.method = int(value)
        self.lighthouse.sweep_sink = self._ekf_sweep if int(value) == 1 else None

    def _set_system_type(self, value) -> None:
        if int(value) in (1, 2) and int(value) != self.lighthouse.system_type:
            self.lighthouse.system_type = int(value)
            self.lighthouse_memory.clear()  # the firmware erases geometry and calibration

    def _reset_estimation(self, value) -> None:
        if int(value):
            self.estimate = np.array([self.kalman["x"], self.kalman["y"], self.kalman["z"]])
            self._ekf = Ekf(EkfParams(initial_x=self.kalman["x"], initial_y=self.kalman["y"],
                                      initial_z=self.kalman["z"]))
            self._ekf_gates = {}
        self.kalman["reset"] = 0
