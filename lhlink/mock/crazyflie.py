"""The simulated Crazyflie: firmware interface, decks, flight stack and body on one clock.

``advance(t)`` moves simulated time forward, firing every scheduled thing
(stabilizer steps, station frames, motion-capture frames, uSD sampling, log
blocks) in time order, so a run is deterministic for a seed whatever drives
the clock: the UDP server in real time, or a test as fast as it can. A part
whose step fails (the estimator, a deck, the flight controller) has that step
skipped and told to :class:`~.health.Health`; the rest of the Crazyflie goes on.

What a reboot resets is built in :meth:`_boot` (parameters at their
defaults, then the persisted ones; logging, setpoints, supervisor, EKF);
what survives it is the world (the body where it is, the room and its
motion capture, the card) and the Crazyflie's storage.
"""
from __future__ import annotations

import math
import os
import struct
from collections import deque
from pathlib import Path

import numpy as np

from lhlink.protocol import mocap as mocap_format
from lhlink.protocol import output, recording
from lhlink.protocol.crtp import Localization, Packet, Port
from lhlink.protocol.firmware import ACTIVE_MARKER_OFF, BUILD_TAGS
from lhlink.protocol.lighthouse_mem import Calibration, Geometry

from ..estimate.constants import GRAVITY
from ..estimate.ekf import SENSOR_BODY, Ekf, EkfParams, OutlierFilter, ekf_models, pass_start
from ..estimate.lighthouse_core_v2 import Measurement, Position, SweepAngle, YawError
from .decks import CATALOG
from .decks.lighthouse import LighthouseDeck
from .decks.usd import UsdDeck
from .flight.planner import DISABLED, IDLE
from .flight.stabilizer import RATE_HZ, STOPPED, Stabilizer
from .health import Health
from .memories import (DeckMemory, EepromMemory, LighthouseMemory, MocapMemory, OneWireMemory,
                       TesterMemory, TrajectoryMemory, UsdMemory)
from .motion import ScriptedBody
from .scene import MocapRecorder, Scene
from .services import high_level, link, supervisor as supervisor_port
from .services.localization import AngleStreams
from .services.log import LogService
from .services.mem import MemoryService
from .services.param import ParamService
from .storage import Storage
from .variables import Registry

TICK_S = 0.005
"""uSD draining, log blocks and status updates run on this tick; the rest at their own rates."""
BOOT_CLOCK_S = 5.0  # the Crazyflie clock reads this at simulated time 0
BOOT_S = 1.0  # a reboot's silence: the STM32 starting again
FLIGHT_DRAIN_V_PER_S = 0.004
EKF_PREDICT_S = 0.010
EKF_WARNING_HOLD_BACK_S = 2.0  # estimator_kalman.c: WARNING_HOLD_BACK_TIME
REST_AFTER_S = 3.0
"""How long a Crazyflie nobody reads stands still before it rests (:meth:`SimCrazyflie.
_may_rest`): by then its estimator and supervisor are as they stay while it stands."""
ATTITUDE_NOISE_DEG = 0.02  # the attitude estimate's jitter, as logged
ATTITUDE_BIAS_DEG = (0.1, 0.6)
"""The range of the roll and pitch a Crazyflie's estimate reads when it is level (its
accelerometer's bias and mounting): a few tenths of a degree, each Crazyflie its own."""
ON, STM_OFF, BOOTING, BOOTLOADER, OFF = "on", "stm off", "booting", "bootloader", "off"
LH_STORAGE = "lh/"
EKF_NOISE_PARAMS = {"kalman.pNAcc_xy": "proc_noise_acc_xy", "kalman.pNAcc_z": "proc_noise_acc_z",
                    "kalman.pNVel": "proc_noise_vel", "kalman.pNPos": "proc_noise_pos",
                    "kalman.pNAtt": "proc_noise_att",
                    "kalman.mNGyro_rollpitch": "meas_noise_gyro_rollpitch",
                    "kalman.mNGyro_yaw": "meas_noise_gyro_yaw"}
"""The EKF's noise parameters: the mock's filter starts from these at a reset."""
# the simulation's parts, as failures name them
FLIGHT, LH_DECK, MOCAP, ESTIMATOR, USD_DECK, LOG = (
    "flight controller", "lighthouse deck", "motion capture", "estimator", "uSD deck",
    "log service")


STORAGE_KEY_DIGITS_STATIONS = 10
"""lighthouse_storage.c ``generateStorageKey`` asserts ``baseStation <= 9`` (one digit), and
``lighthouseStorageInitializeGeoDataFromStorage`` asks it for every station at boot."""


def _storage_key_warning(max_n_bs: int) -> str:
    """The mock's console line for a build the real firmware cannot boot: with more than ten
    stations, lighthouse_storage.c asserts at boot (the Crazyflie resets, again and again).
    The mock goes on, keeping every station, as the Kconfig's range (to 16) means it to."""
    if max_n_bs <= STORAGE_KEY_DIGITS_STATIONS:
        return ""
    return (f"LH: (lhlink mock) a firmware built with CONFIG_DECK_LIGHTHOUSE_MAX_N_BS={max_n_bs} "
            "asserts here at boot (lighthouse_storage.c generateStorageKey: "
            "ASSERT(baseStation <= 9)); the mock goes on as if it did not\n")


class SimCrazyflie:
    def __init__(self, scene: Scene, card: Path, state: Path | None = None,
                 health: Health | None = None, build: str | None = None):
        self.scene = scene
        # the firmware build it runs (protocol.firmware.BUILDS): its scene's, unless told
        self.build = build or scene.firmware
        self.health = health or Health()
        self.card = Path(card)
        self.storage = Storage(state)
        self.rng = np.random.default_rng(scene.seed)
        bias = np.random.default_rng((scene.seed, 1))  # apart from rng: its draws stay the same
        self.attitude_bias_deg = (bias.uniform(*ATTITUDE_BIAS_DEG, 2) * bias.choice((-1, 1), 2)
                                  ).tolist() + [0.0]
        self.t = 0.0
        self.outbox: list[Packet] = []
        self.body = scene.motion if getattr(scene.motion, "dynamic", None) is not None \
            else ScriptedBody(scene.motion)
        self.mocap = MocapRecorder(scene.mocap, self.rng)
        self.mocap_recordings: dict[str, object] = {}
        self.mocap_memory = MocapMemory()
        self._mocap_written: set[Path] = set()
        self.persisted: list[tuple[int, int]] = []
        self.flight_s = 0.0
        self.power = ON
        # whether anybody may read what the Crazyflie computes now: a client on its link (the
        # server says), or whoever drives it directly (a test, a bench), as by default
        self.watched = True
        self._boot_at = -BOOT_CLOCK_S  # simulated time the Crazyflie's clock started
        self._powered_at = None
        self._boot()

    # the world's clocks and truth
    def cf_us(self, t_s: float) -> int:
        """The Crazyflie's microsecond clock (it restarts at a reboot) at simulated time ``t_s``."""
        return int(round((t_s - self._boot_at) * (1 + self.scene.clock_drift_ppm * 1e-6) * 1e6))

    def pose(self, t_s: float) -> np.ndarray:
        return self.body.position(t_s)

    def console(self, text: str) -> None:
        self.outbox.extend(link.console_lines(text))

    # what a boot builds
    def _boot(self) -> None:
        self.params = Registry.firmware("param")
        self.logvars = Registry.firmware("log")
        self._param_cache = {}
        self.estimate = np.zeros(3)  # the estimator starts at kalman.initialX/Y/Z
        self.delta = 0.0
        self.stabilizer = Stabilizer(self.body, self._param_value, self.console)
        self.lighthouse_memory = LighthouseMemory(self.scene.max_n_bs)
        self._load_lighthouse()
        self.usd = UsdDeck(self.card, self.logvars, self.console, mounted="usd" in self.scene.decks,
                           stalls_rng=np.random.default_rng([self.scene.seed, 1])
                           if self.scene.card_stalls else None, build=self.build)
        self.lighthouse = LighthouseDeck(self.scene.system, self.lighthouse_memory, self.scene.noise,
                                         self.rng, self._emit, self._on_estimate, self.build,
                                         self.scene.max_n_bs)
        if self.lighthouse.core is not None:
            self.lighthouse.measurement_sink = self._ekf_enqueue
            self.lighthouse.kalman_pose = lambda: (self._ekf.S[:3], self._ekf.R)
        self.lighthouse.logs = self.usd.logs
        self.lighthouse.angle_stream = AngleStreams(
            self.params, self.lighthouse_memory, lambda: self.lighthouse.system_type, self.outbox,
            self.build).send
        # the scene's processor by name for its room (the firmware's differs between LH1 and LH2)
        self.lighthouse.pulse_processor = self.scene.pulse_processor.for_system(
            self.scene.system.system_type)
        if self.storage.get(LH_STORAGE + "systemType") is not None:
            self.lighthouse.system_type = self.storage.get(LH_STORAGE + "systemType")[0]
        elif self.scene.preload_geometry:
            self.lighthouse.system_type = self.scene.system.system_type
        self.tester = TesterMemory()
        serial = self.rng.integers(0, 256, 12, dtype=np.uint8).tobytes()
        self.cpu_id = serial
        self.eeprom = EepromMemory(self.storage)
        decks = [CATALOG[d] for d in self.scene.decks]
        one_wire = [OneWireMemory(d.vid, d.pid, d.driver, bytes([k + 1]) + serial[:7])
                    for k, d in enumerate(decks)]
        self.memories = MemoryService([self.eeprom, *one_wire, TrajectoryMemory(self.stabilizer.planner),
                                       self.lighthouse_memory, self.tester, UsdMemory(self.usd),
                                       DeckMemory([(d.driver, d.memory_bits) for d in decks]),
                                       self.mocap_memory])
        self.log = LogService(self.logvars)
        self.param_service = ParamService(self.params, self.storage)
        self._bind()
        self.param_service.load_persisted()
        self._set_method(self.lighthouse.method)
        self._led_mode = self.led_mode
        self._led_lit = self._led_mode != ACTIVE_MARKER_OFF
        self.mocap.leds(self._led_lit, self.t)
        self._logs_before_leds = 0
        self._next_tick = self._next_step = self.t
        self._stalled: set[str] = set()  # parts stopped until this boot ends (Health.stopped)
        self.resting = False  # see _may_rest
        self._still_since, self._still_pose = None, None
        self._step_count = 0
        # the sweeps' outlier filter: one for every station (estimator_kalman.c's
        # sweepOutlierFilterState, both builds), reset with the filter
        self._ekf, self._ekf_gate, self._since_predict = Ekf(self._ekf_params()), OutlierFilter(), 0.0
        # 2026.08: estimatorEnqueue's (t_us, measurement), for the Kalman task's next pass
        self._ekf_queue: deque[tuple[int, Measurement]] = deque()
        self._start_kalman_task(self.cf_us(self.t) // 1000)
        self._ekf_warned_at = -math.inf  # estimator_kalman.c holds the reset warning back 2 s
        self._models, self._models_for = {}, None
        self._boot_console = (
            "SYS: ----------------------------\n"
            "SYS: Crazyflie 2.1 is up and running!\n"
            f"SYS: Build {BUILD_TAGS[self.build]} (lhlink mock) CLEAN\n"
            f"SYS: I am 0x{self.cpu_id.hex().upper()} and I have 1024KB of flash!\n"
            f"DECK_CORE: {len(decks)} deck(s) found\n"
            + "".join(f"DECK_CORE: Calling INIT on driver {d.driver} for deck {k}\n"
                      for k, d in enumerate(decks)) +
            "SYS: Self test passed!\n" + _storage_key_warning(self.scene.max_n_bs))

    def _load_lighthouse(self) -> None:
        """Geometry and calibration persisted to flash, else (a ready Crazyflie) the scene's."""
        geos = {int(k.rsplit("/", 1)[1]): Geometry.from_bytes(self.storage.get(k))
                for k in self.storage.keys(LH_STORAGE + "geo/")}
        cals = {int(k.rsplit("/", 1)[1]): Calibration.from_bytes(self.storage.get(k))
                for k in self.storage.keys(LH_STORAGE + "cal/")}
        if not geos and not cals and self.scene.preload_geometry:
            geos, cals = self.scene.system.geometries, self.scene.system.calibrations
        self.lighthouse_memory.load(geos, cals)

    # power: the radio chip's commands, reboots
    def _power_command(self, target: int, command: int, args: bytes) -> list[Packet]:
        if target == link.NRF51:
            if command == link.ALL_OFF:
                self._cut_power(OFF)
            elif command == link.SYS_OFF:
                self._cut_power(STM_OFF)
            elif command == link.SYS_ON and self.power == STM_OFF:
                self._reboot()
            elif command == link.RESET_INIT:
                address = self.cpu_id[:4]
                return [link.radio_reply(target, command, address + b"\0")]
            elif command == link.RESET:
                if args[:1] == b"\x00":
                    self._cut_power(BOOTLOADER)
                else:
                    self._reboot()
            return [link.radio_reply(target, command)]
        if self.power == BOOTLOADER and command == link.BOOTLOADER_GET_INFO:
            return [link.bootloader_info(target, self.cpu_id)]
        if self.power == BOOTLOADER and command == link.RESET_INIT:
            return [link.radio_reply(target, command, self.cpu_id[:4] + b"\0")]
        return []

    def _cut_power(self, state: str) -> None:
        """The STM32 stops: logging cut without its CRC (as on power loss), motors off."""
        if self.usd.logging:
            self.usd.cut()
        self.power = state
        self.outbox.clear()

    def _reboot(self) -> None:
        self._cut_power(BOOTING)
        self._powered_at = self.t

    def _finish_boot(self) -> None:
        self._boot_at = self.t
        self.power = ON
        self._boot()

    # simulation
    def advance(self, t_end: float) -> None:
        self._rest_or_wake()
        if self.resting:
            self._rest_until(t_end)
            return
        t_lh = t_mc = None  # when the deck and the motion capture are due: asked again only
        # after they fired (nothing else inside this call moves them) or the Crazyflie booted
        while True:
            if self.power == BOOTING and self.t >= self._powered_at + BOOT_S:
                self._finish_boot()
                t_lh = t_mc = None
            on = self.power == ON
            if t_lh is None:
                t_lh = self.lighthouse.next_time() if on and "lighthouse" in self.scene.decks \
                    and LH_DECK not in self._stalled else math.inf
            if t_mc is None:
                t_mc = self.mocap.next_time() if MOCAP not in self._stalled else math.inf
            t_tick = self._next_tick if on else math.inf
            t_step = self._next_step
            t_next = min(t_lh, t_mc, t_tick, t_step)
            if t_next > t_end:
                break
            self.t = t_next
            if t_next == t_step:
                self._guarded(FLIGHT, self._step, t_next, on)
            elif t_next == t_lh:
                t_lh = None
                if not self._guarded(LH_DECK, self.lighthouse.fire, t_next, self.cf_us, self.body):
                    self._stall_if_stuck(LH_DECK, self.lighthouse.next_time())
            elif t_next == t_mc:
                t_mc = None
                if not self._guarded(MOCAP, self.mocap.fire, t_next, self.pose):
                    self._stall_if_stuck(MOCAP, self.mocap.next_time())
            else:
                self._tick(t_next)
        self.t = max(self.t, t_end)

    def _may_rest(self) -> bool:
        """Whether nothing the Crazyflie computes now can be read: no client (``watched``), the
        card not logging, no recording playing, the body still where it stood, its motors
        stopped and nothing planned. After :data:`REST_AFTER_S` of that it rests: its clock, body, motion capture
        and schedules go on, the deck, estimator and flight stack are skipped (what they would
        compute at rest is what they computed last), until a client comes or anything
        changes (:meth:`_wake`)."""
        s = self.stabilizer
        return not self.watched and self.power == ON and not self.usd.logging \
            and not self.lighthouse.replaying and self.body.still and s.motors == STOPPED and s.planner.state in (IDLE, DISABLED) \
            and not self._param_value("motorPowerSet.enable")

    def _rest_or_wake(self) -> None:
        quiet = self._may_rest()
        pose = (tuple(self.body.state.position), tuple(self.body.state.q)) if quiet else None
        if not quiet or pose != self._still_pose:  # (from the first look at it still)
            if self.resting:
                self._wake()
            self._still_since, self._still_pose = (self.t if quiet else None), pose
            return
        self.resting = self.resting or self.t - self._still_since >= REST_AFTER_S

    def _rest_until(self, t_end: float) -> None:
        """At rest, up to ``t_end`` at once: the stabilizer's steps and the ticks only counted
        (the body's clock moved on with them), the motion capture's frames of the still body."""
        dt = 1.0 / RATE_HZ
        if self._next_step <= t_end:
            n = int((t_end - self._next_step) // dt) + 1
            self._next_step += n * dt
            self.stabilizer.steps += n
            if self.body.at_rest:
                self.body.idle(n * dt)
            else:  # a scripted body standing: its script's clock
                self.body.step(n * dt, STOPPED)
        if self._next_tick <= t_end:
            self._next_tick += (int((t_end - self._next_tick) // TICK_S) + 1) * TICK_S
        if self.mocap.next_time() <= t_end and MOCAP not in self._stalled:
            self._guarded(MOCAP, self.mocap.fire_still, t_end, self.pose)
        self.t = max(self.t, t_end)

    def _wake(self) -> None:
        """Out of rest: the deck's stations sweep on from now (it saw them throughout), and the
        Kalman task passes on from now on its prediction grid, with the filter as it was."""
        self.resting = False
        now_us = self.cf_us(self.t)
        self.lighthouse.resume(self.t, now_us)
        self._start_kalman_task(now_us // 1000)
        self._ekf_queue.clear()

    def _guarded(self, part: str, step, *args) -> bool:
        """One step of a part; a failure skips that step only (told to ``health``). True if it ran."""
        try:
            step(*args)
        except Exception as e:  # noqa: BLE001 - any failure of one step, kept to that step
            self.health.failed(part, e, self.t)
            return False
        return True

    def _stall_if_stuck(self, part: str, next_s: float) -> None:
        if next_s <= self.t:  # its failed step is due again at once: it would never let time on
            self._stalled.add(part)
            self.health.stopped(part)

    def _step(self, t: float, on: bool) -> None:
        """One stabilizer step (the body moves whether or not the STM32 runs: unpowered, it falls)."""
        self._next_step = t + 1.0 / RATE_HZ  # first: a step that fails is skipped, not retried
        if on:
            self.stabilizer.step(t)
        else:
            self.stabilizer.motors = STOPPED
            if self.body.at_rest:
                self.body.idle(1.0 / RATE_HZ)
            else:
                for _ in range(2):
                    self.body.step(0.5 / RATE_HZ, STOPPED)
        if any(m > 0 for m in self.stabilizer.motors):
            self.flight_s += 1.0 / RATE_HZ

    def _tick(self, t: float) -> None:
        """The tick's parts, each on its own: a failing estimator stops neither the card nor the
        log data. The deck first: the frames its UART has carried by now reach the pulse
        processor, and what the core enqueues from them waits for the Kalman task's passes at
        their times, which the estimator runs next."""
        self._next_tick = t + TICK_S
        now_us = self.cf_us(t)
        self._guarded(LH_DECK, self.lighthouse.update_status, t, self.cf_us)
        if self.lighthouse.core is None:
            self._guarded(ESTIMATOR, self._ekf_tick, t)
        else:  # the card's sample due now reads the Kalman task's pass of its millisecond
            self._guarded(ESTIMATOR, self._kalman_task, t, self.usd.next_sample_ms(now_us))
        self._guarded(USD_DECK, self.usd.advance, now_us, TICK_S)
        if self.lighthouse.core is not None:
            self._guarded(ESTIMATOR, self._kalman_task, t)
        self._guarded(LOG, self._log_tick, now_us)

    def _log_tick(self, now_us: int) -> None:
        self.outbox.extend(self.log.tick(now_us / 1000))

    # the EKF, for lighthouse.method 1: the offline replay's filter, run live
    def _ekf_params(self) -> EkfParams:
        v = self._param_value
        return EkfParams(initial_x=v("kalman.initialX"), initial_y=v("kalman.initialY"),
                         initial_z=v("kalman.initialZ"), initial_yaw=v("kalman.initialYaw"),
                         sweep_std_lh1=v("lighthouse.sweepStd"), sweep_std_lh2=v("lighthouse.sweepStd2"),
                         **{field: v(name) for name, field in EKF_NOISE_PARAMS.items()})

    def _ekf_tick(self, t: float) -> None:
        """The 2021 build's filter, for lighthouse.method 1: a prediction every other tick, each
        sweep taken as the deck gives it. (2026.08 feeds its Kalman task in either method, method
        0 the crossing beam's positions and yaw errors: :meth:`_kalman_task`.)"""
        if self.lighthouse.method != 1:
            return
        ekf = self._ekf
        ekf.add_process_noise(int(round(TICK_S * 1000)))
        self._since_predict += TICK_S
        if self._since_predict >= EKF_PREDICT_S - 1e-9:
            acc = np.asarray(self._accelerometer_g()) * GRAVITY
            gyro = np.radians(self._gyro_dps())
            ekf.predict(acc, gyro, self._since_predict, self.body.flying)
            self._since_predict = 0.0
        self._finalize_supervised(t)
        self.estimate = ekf.position.astype(float)

    def _finalize_supervised(self, t: float) -> None:
        """The end of a pass: finalize, and the supervisor's reset with its console warning (held
        back 2 s, estimator_kalman.c's WARNING_HOLD_BACK_TIME)."""
        if self._ekf.finalize_supervised() and t - self._ekf_warned_at >= EKF_WARNING_HOLD_BACK_S:
            self._ekf_warned_at = t
            self.console("State out of bounds, resetting\n")

    def _ekf_sweep(self, t_ms: float, station: int, sensor: int, sweep: int, raw: float) -> None:
        """One sweep for the EKF, from the deck's frame (a failure is the estimator's, not the deck's)."""
        self._guarded(ESTIMATOR, self._ekf_update, station, sensor, sweep, raw, t_ms)

    def _ekf_update(self, station: int, sensor: int, sweep: int, raw: float, t_ms: float) -> None:
        models = self._ekf_models()
        if (station, sweep) not in models:
            return
        origin, rot, model, tilt = models[station, sweep]
        std = self._ekf.params.sweep_std_lh1 if self.lighthouse.system_type == 1 \
            else self._ekf.params.sweep_std_lh2
        self._ekf.update_sweep(SENSOR_BODY[sensor], origin, rot, model, tilt, raw, std,
                               self._ekf_gate, t_ms)

    def _ekf_enqueue(self, t_us: int, m: Measurement) -> None:
        """2026.08: a measurement the Lighthouse core enqueued at ``t_us``, for the Kalman task's
        next pass (it takes its queue every 1 ms, so its 20 slots never fill at the Lighthouse's
        rates)."""
        self._ekf_queue.append((t_us, m))

    def _start_kalman_task(self, now_ms: int) -> None:
        """2026.08's Kalman task as it starts (kalmanTask, kalmanCoreInit): its predictions on a
        10 ms grid of the Crazyflie's clock (``nextPredictionMs = nowMs + 10`` after each, the task
        started with the clock, as the uSD task's fixed-frequency loop is: the card's 100 Hz
        samples come at the predictions), the first due now or at the next grid point."""
        interval = self._ekf.params.predict_interval_ms
        self._next_prediction_ms = -(-now_ms // interval) * interval
        self._last_prediction_ms = self._next_prediction_ms - interval  # kalmanCore's lastPredictionMs
        self._pass_ms = self._noise_ms = now_ms

    def _kalman_task(self, t: float, until_ms: int | None = None) -> None:
        """2026.08's Kalman task (estimator_kalman.c ``kalmanTask``) up to the Crazyflie's clock
        now: one pass per millisecond, run here where a pass does more than add process noise.
        A pass at or after ``nextPredictionMs`` predicts, over the milliseconds since the last
        prediction, with the IMU as it is now (the mock's IMU gives the filter one sample per
        prediction: the sub-sampler's mean of one; with the IMU noise off, the sample the card
        logs at that instant) and ``supervisorIsFlying()``; every pass takes the measurements
        enqueued before it (``updateQueuedMeasurements``, each at the first pass at or after its
        time), then finalizes, and the supervisor resets a state out of bounds. With
        ``until_ms``, the passes up to that millisecond only."""
        ekf, queue = self._ekf, self._ekf_queue
        now_ms = self.cf_us(t) // 1000
        if until_ms is not None:
            now_ms = min(now_ms, until_ms)
        while True:
            n = self._next_prediction_ms
            if queue:
                n = min(n, max(-(-queue[0][0] // 1000), self._pass_ms + 1))
            if n > now_ms:
                break
            prediction = None
            if n >= self._next_prediction_ms:
                acc = np.asarray(self._accelerometer_g()) * GRAVITY
                prediction = (acc, np.radians(self._gyro_dps()),
                              (n - self._last_prediction_ms) / 1000,
                              self.stabilizer.supervisor.is_flying)
                self._last_prediction_ms = n
                self._next_prediction_ms = n + ekf.params.predict_interval_ms
            self._noise_ms = pass_start(ekf, n, self._noise_ms, prediction)
            while queue and queue[0][0] <= n * 1000:
                self._ekf_measurement(queue.popleft()[1], n)
            self._pass_ms = n
            self._finalize_supervised(t)
        self.estimate = ekf.position.astype(float)

    def _ekf_measurement(self, m: Measurement, now_ms: int) -> None:
        """One queued measurement into the filter (estimator_kalman.c's updateQueuedMeasurements)
        in the Kalman task's pass at ``now_ms``."""
        if isinstance(m, SweepAngle):
            models = self._ekf_models()
            if (m.base_station, m.sweep) not in models:
                return
            origin, rot, model, tilt = models[m.base_station, m.sweep]
            self._ekf.update_sweep(SENSOR_BODY[m.sensor], origin, rot, model, tilt, m.angle, m.std,
                                   self._ekf_gate, float(now_ms))
        elif isinstance(m, YawError):
            self._ekf.update_yaw_error(m.yaw_error, m.std)
        elif isinstance(m, Position):
            self._ekf.update_position(m.position, m.std)

    def _ekf_models(self):
        onboard = self.lighthouse.onboard()
        if self._models_for is not onboard:
            self._models = ekf_models(onboard)
            self._models_for = onboard
        return self._models

    def _emit(self, event: str, t_us: int, payload) -> None:
        self.usd.event(event, t_us, payload)

    def _on_estimate(self, position: np.ndarray, delta: float) -> None:
        self.estimate, self.delta = position, delta  # (2021's crossing beam: the estimator's)

    # the IMU and the attitude the estimator reports
    def _accelerometer_g(self) -> tuple:
        return tuple(a + self.rng.normal(0, self.scene.acc_std_g) if self.scene.acc_std_g else a
                     for a in self.body.accelerometer_g())

    def _gyro_dps(self) -> np.ndarray:
        rates = np.degrees(self.body.state.omega)
        return rates + self.rng.normal(0, self.scene.gyro_std_dps, 3) if self.scene.gyro_std_dps else rates

    def _attitude_deg(self, i: int) -> float:
        state = self.stabilizer.state()
        value = (state.roll_deg, state.pitch_deg, state.yaw_deg)[i] + self.attitude_bias_deg[i]
        return value + float(self.rng.normal(0, ATTITUDE_NOISE_DEG))

    # requests from the link
    def handle(self, pk: Packet) -> list[Packet]:
        if self.power == OFF:
            return []
        command = link.radio_command(pk)
        if command is not None:
            return self._power_command(*command)
        if self.power != ON:
            return []
        if pk.port == Port.LINKCTRL:
            return link.handle_linkctrl(pk)
        replies = self._boot_console_lines()
        if pk.port == Port.PLATFORM:
            return replies + link.handle_platform(pk, self.stabilizer.supervisor,
                                                  BUILD_TAGS[self.build])
        if pk.port == Port.PARAM:
            return replies + self.param_service.handle(pk)
        if pk.port == Port.LOGGING:
            return replies + self.log.handle(pk)
        if pk.port == Port.MEM:
            return replies + self.memories.handle(pk)
        if pk.port == Port.LOCALIZATION:
            return replies + self._localization(pk)
        if pk.port == Port.SUPERVISOR:
            return replies + supervisor_port.handle(self.stabilizer.supervisor, pk, self.t)
        commander = self.stabilizer.commander
        if pk.port == Port.COMMANDER and pk.channel == 0:
            commander.rpyt(pk.data, self.t)
        elif pk.port == Port.COMMANDER_GENERIC:
            commander.generic(pk.channel, pk.data, self.t, self.stabilizer.state())
        elif pk.port == Port.SETPOINT_HL:
            high_level.handle(self.stabilizer.planner, pk.data, self.t)
        return replies

    def _boot_console_lines(self) -> list[Packet]:
        """The boot messages, given to the first client that talks to this boot of the Crazyflie.

        The firmware queues them for whoever polls first; the mock holds them back from link-control
        traffic (pings, echo probes, scans), so a raw echo after a reboot is answered at once, as
        cflib's system tests expect of a real Crazyflie, and cflib's console still sees them when a
        ``Crazyflie`` connects (its first request is to the platform or parameter port).
        """
        if not self._boot_console:
            return []
        text, self._boot_console = self._boot_console, ""
        return link.console_lines(text)

    def _localization(self, pk: Packet) -> list[Packet]:
        d = pk.data
        if pk.channel != Localization.GENERIC or not d:
            return []
        if d[0] == Localization.LH_PERSIST_DATA and len(d) >= 5:
            geo, cal = struct.unpack_from("<HH", d, 1)
            self.persisted.append((geo, cal))
            for sid in range(self.lighthouse_memory.stations):  # lhPersistDataWorker: bits
                # past the build's stations are ignored, and the answer is still success
                if geo >> sid & 1:
                    self.storage.store(f"{LH_STORAGE}geo/{sid}",
                                       self.lighthouse_memory.geometries[sid].to_bytes())
                if cal >> sid & 1:
                    self.storage.store(f"{LH_STORAGE}cal/{sid}",
                                       self.lighthouse_memory.calibrations[sid].to_bytes())
            self.storage.store(LH_STORAGE + "systemType", bytes([self.lighthouse.system_type]))
            return [Packet(Port.LOCALIZATION, Localization.GENERIC,
                           bytes([Localization.LH_PERSIST_DATA, 1]))]
        if d[0] == Localization.EMERGENCY_STOP:
            self.stabilizer.supervisor.emergency_stop = True
        elif d[0] == Localization.EMERGENCY_STOP_WATCHDOG:
            self.stabilizer.supervisor.emergency_watchdog_s = self.t
        return []

    def set_param(self, name: str, value) -> None:
        """Write a parameter as a client's write request would (read-only ones refuse)."""
        var = self.params.by_name(name)
        if var is None or var.read_only:
            raise KeyError(f"no writable parameter {name}")
        var.set(type(var.value)(value))

    def _param_value(self, name: str):
        var = self._param_cache.get(name)
        if var is None:
            var = self._param_cache[name] = self.params.by_name(name)
        return var.getter() if var.getter else var.value  # Variable.get, without its call

    @property
    def led_mode(self) -> int:
        return int(self._param_value("activeMarker.mode"))

    # the parameters and log variables the simulation computes or listens to
    def _bind(self) -> None:
        p, lv = self.params.bind, self.logvars.bind
        sup = self.stabilizer.supervisor
        planner = self.stabilizer.planner
        for deck in self.scene.decks:
            p(CATALOG[deck].param, get=lambda: 1)
        if "flow2" in self.scene.decks or "zranger2" in self.scene.decks:
            lv("range.zrange", get=lambda: int(max(0.0, self.body.state.position[2]) * 1000))
        p("cpu.flash", get=lambda: 1024)
        for i in range(3):
            p(f"cpu.id{i}", get=lambda i=i: int.from_bytes(self.cpu_id[4 * i:4 * i + 4], "little"))
        p("firmware.revision0", get=lambda: 0x6C686C6B)
        p("system.selftestPassed", get=lambda: 1)
        p("usd.canLog", get=lambda: int(self.usd.can_log))
        p("usd.logging", get=lambda: int(self.usd.logging),
          set=lambda v: self.usd.set_logging(int(v), self.cf_us(self.t)))
        p("activeMarker.mode", set=self._led_mode_changed)
        p("lighthouse.method", get=lambda: self.lighthouse.method, set=self._set_method)
        p("lighthouse.systemType", get=lambda: self.lighthouse.system_type, set=self._set_system_type)
        p("lighthouse.lh2maxRate", set=self._set_lh2_max_rate)
        p("lighthouse.bsAvailable", get=self.lighthouse.available_bitmap)
        p("kalman.resetEstimation", get=lambda: 0, set=self._reset_estimation)
        p("stabilizer.estimator").value = 2  # the Kalman filter, which the Lighthouse deck selects
        p("stabilizer.controller").value = 1  # the PID controller
        p("stabilizer.stop", set=lambda v: setattr(sup, "param_emergency_stop", int(v)))
        p("supervisor.tmblChckEn", set=lambda v: setattr(sup, "tumble_check_enabled", int(v)))
        p("hlCommander.groupmask", get=lambda: planner.group_mask,
          set=lambda v: setattr(planner, "group_mask", int(v)))
        p("memTst.resetW", get=lambda: self.tester.reset_requested,
          set=lambda v: setattr(self.tester, "reset_requested", int(v)))
        defaults = EkfParams()
        for name, field in EKF_NOISE_PARAMS.items():  # set at the filter's init, not defaults
            p(name).value = getattr(defaults, field)

        truth = self.body
        for i, axis in enumerate("xyz"):
            lv(f"stateEstimate.{axis}", get=lambda i=i: float(self.estimate[i]))
            lv(f"kalman.state{axis.upper()}", get=lambda i=i: float(self.estimate[i]))
            lv(f"kalman.var{'P' + axis.upper()}", get=lambda i=i: self._variance(i))
            lv(f"stateEstimate.v{axis}", get=lambda i=i: float(truth.state.velocity[i]))
            lv(f"stateEstimate.a{axis}", get=lambda i=i: float(truth.state.acceleration[i]) / GRAVITY)
            lv(f"acc.{axis}", get=lambda i=i: float(self._accelerometer_g()[i]))
            lv(f"gyro.{axis}", get=lambda i=i: float(self._gyro_dps()[i]))
            lv(f"lighthouse.{axis}", get=lambda i=i: float(self.estimate[i]))
        for i, name in enumerate(("roll", "pitch", "yaw")):
            lv(f"stabilizer.{name}", get=lambda i=i: self._attitude_deg(i))
            lv(f"stateEstimate.{name}", get=lambda i=i: self._attitude_deg(i))
            lv(f"controller.cmd_{name}", get=lambda i=i: float(self.stabilizer.controller.command[i]))
        for i, name in enumerate(("qw", "qx", "qy", "qz")):
            lv(f"stateEstimate.{name}", get=lambda i=i: float(truth.state.q[i]))
        lv("stabilizer.thrust", get=lambda: float(self.stabilizer.controller.thrust))
        lv("controller.cmd_thrust", get=lambda: float(self.stabilizer.controller.thrust))
        for i in range(4):
            lv(f"motor.m{i + 1}", get=lambda i=i: int(self.stabilizer.motors[i]))
            lv(f"motor.m{i + 1}req", get=lambda i=i: int(self.stabilizer.motors[i]))
        lv("supervisor.info", get=lambda: sup.info)
        lv("sys.canfly", get=lambda: int(sup.can_fly))
        lv("sys.isFlying", get=lambda: int(sup.is_flying))
        lv("sys.isTumbled", get=lambda: int(sup.tumbled))
        lv("lighthouse.status", get=lambda: self.lighthouse.status)
        lv("lighthouse.bsReceive", get=lambda: self.lighthouse.received)
        lv("lighthouse.bsAvailable", get=self.lighthouse.available_bitmap)
        lv("lighthouse.bsGeoVal", get=lambda: self.lighthouse.valid_bitmaps()[0])
        lv("lighthouse.bsCalVal", get=lambda: self.lighthouse.valid_bitmaps()[1])
        lv("lighthouse.delta", get=lambda: self.delta)
        lv("pm.vbat", get=self._vbat)
        lv("pm.vbatMV", get=lambda: int(self._vbat() * 1000))
        lv("pm.batteryLevel", get=lambda: int(max(0, min(100, (self._vbat() - 3.0) / 1.2 * 100))))
        lv("memTst.errCntW", get=lambda: self.tester.error_count)
        if self.lighthouse.core is not None:
            self._bind_core(self.lighthouse.core)

    def _bind_core(self, core) -> None:
        """2026.08: the ``lighthouse`` log group is its core's, and so are the parameters it
        reads (``lighthouse.method``, ``lh2maxRate`` and ``systemType`` go through the deck)."""
        p, lv = self.params.bind, self.logvars.bind
        for name, get in core.log_values().items():
            if self.logvars.by_name(f"lighthouse.{name}") is not None:
                lv(f"lighthouse.{name}", get=get)
        mask = (1 << core.n_bs) - 1
        lv("lighthouse.bsGeoVal", get=lambda: self.lighthouse.valid_bitmaps()[0] & mask)
        lv("lighthouse.bsCalVal", get=lambda: self.lighthouse.valid_bitmaps()[1] & mask)
        p("lighthouse.bsAvailable", get=lambda: core.available)
        p("lighthouse.bsCalibReset", set=lambda v: setattr(core, "calib_status_reset", int(v)))
        p("lighthouse.fwdToEstimator", set=lambda v: setattr(core, "enable_estimator", int(v)))
        p("lighthouse.sweepStd", set=lambda v: setattr(core, "sweep_std", float(v)))
        p("lighthouse.sweepStd2", set=lambda v: setattr(core, "sweep_std_lh2", float(v)))
        core.enable_estimator = int(self._param_value("lighthouse.fwdToEstimator"))
        core.sweep_std = float(self._param_value("lighthouse.sweepStd"))
        core.sweep_std_lh2 = float(self._param_value("lighthouse.sweepStd2"))

    def _variance(self, i: int) -> float:
        if self.lighthouse.method == 1 or self.lighthouse.core is not None:
            return float(self._ekf.P[i, i])
        return 1e-6 if self.lighthouse.status == 2 else 100.0

    def _vbat(self) -> float:
        return self.scene.battery_v - FLIGHT_DRAIN_V_PER_S * self.flight_s

    def _led_mode_changed(self, value) -> None:
        value = int(value)
        if value == self._led_mode:
            return  # the deck's task reports changes only
        self._led_mode = value
        self._emit("activeMarkerModeChanged", self.cf_us(self.t), (value,))
        lit = value != ACTIVE_MARKER_OFF
        if lit == self._led_lit:
            return
        self._led_lit = lit
        self.mocap.leds(lit, self.t)
        if lit:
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
        if os.path.lexists(path) and path not in self._mocap_written:
            self.console(f"mocap: {path.name} exists on the card; not replaced\n")
            return
        try:
            output.write(path, self.mocap_memory.data, force=path in self._mocap_written)
        except OSError as e:
            self.console(f"mocap: {path.name} not saved: {e.strerror or e}\n")
            return
        self._mocap_written.add(path)

    def _set_method(self, value) -> None:
        self.lighthouse.method = int(value)
        self.lighthouse.sweep_sink = self._ekf_sweep if int(value) == 1 else None

    def _set_system_type(self, value) -> None:
        if int(value) in (1, 2) and int(value) != self.lighthouse.system_type:
            self.lighthouse.system_type = int(value)
            self.lighthouse_memory.clear()  # the firmware erases geometry and calibration

    def _set_lh2_max_rate(self, value) -> None:
        self.lighthouse.lh2_max_rate_hz = int(value)
        self.lighthouse._onboard = None  # rebuilt with the new rate at the next frame

    def _reset_estimation(self, value) -> None:
        if int(value):
            v = self._param_value
            self.estimate = np.array([v("kalman.initialX"), v("kalman.initialY"), v("kalman.initialZ")])
            self._ekf = Ekf(self._ekf_params())
            self._ekf_gate = OutlierFilter()
            now_ms = self.cf_us(self.t) // 1000  # kalmanCoreInit: lastPredictionMs = nowMs
            self._last_prediction_ms = self._noise_ms = min(now_ms, self._next_prediction_ms - 1)
