"""The Lighthouse deck: raw sweep angles from the true stations, and the onboard pipeline on them.

The scene's stations (true geometry and calibration) sweep the deck's four
sensors at their rates: LH1 stations take turns at 30 frames/s each, LH2
stations spin at slightly different rates near 50/s. Each frame's raw angles
come from the calibration measurement model at the true pose, with noise and
occlusion. With a pulse processor named, those angles become the FPGA's
frames (``fpga``, ``fpga_lh1``) and the firmware's pulse processor turns them
back into angles, losing what it loses. The onboard side only knows what the
Lighthouse memory holds: it corrects the raw angles with that calibration and
estimates with that geometry, exactly as ``lhlink.estimate`` replays it
offline.

A deck of ``build`` 2026.08 (``lhlink.protocol.firmware.FIRMWARE_RELEASE``) hands each station's
angles to that firmware's Lighthouse core (:mod:`lhlink.estimate.lighthouse_core_v2`): the LH2
throttle, method 0's crossing beam or method 1's sweeps, enqueued for the estimator with their
``est*`` events, the ``lighthouse`` log group and status bitmaps as 2026.08 computes them; it
logs none of the 2021 build's Lighthouse events. The build's pulse processor on the FPGA's
frames comes from :meth:`LighthouseDeck._new_processor`: on 2026.08 its own
(:class:`lhlink.estimate.pulse_v2.PulseProcessorV2`), writing into the core's result struct.

LH2 stations may be any number, on channels 0-15, each spinning at its
channel's rate (the firmware's ``CYCLE_PERIODS``: 50.05 to 54.1 revolutions/s);
a channel past the build's stations (the Lighthouse memory's,
``CONFIG_DECK_LIGHTHOUSE_MAX_N_BS``) still sweeps the deck, and the onboard
side drops it, as the firmware's pulse processor does (``handleAngles``).
"""
from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from lhlink.protocol.firmware import BUILDS, FIRMWARE_RELEASE
from lhlink.protocol.lighthouse_mem import MAX_STATIONS
from lhlink.protocol.system_config import SystemConfig

from ...errors import ChoiceError
from ...estimate import crossing_beam, measurement, registry
from ...estimate.calibration import correct
from ...estimate.constants import LH1, LH2, N_SENSORS, SENSOR_POSITIONS_M
from ...estimate.frames import (CYCLE_PERIODS, DIAGONAL_MEMORY_MS, MASK, TICKS_PER_US, Frame,
                                Trigger, estimate_triggered)
from ...estimate.lighthouse_core_v2 import (SWEEP_ID_SECOND, LighthouseCoreV2, Measurement,
                                            trigger)
from ...estimate.live import LiveCrossingBeam
from ...estimate.pulse_v1 import PulseProcessorV1, Sweep
from ...estimate.pulse_v2 import DEFAULT_MAX_N_BS, PulseProcessorV2, lh2_processor
from ...estimate.registry import DATASET_BUILD, IDEAL, PulseProcessorSpec
from ...estimate.system import LighthouseSystem
from ..memories import LighthouseMemory
from . import fpga, fpga_lh1

LH1_FRAME_HZ = 30.0
RECEIVING_TIMEOUT_S = 0.5
STATUS_INTERVAL_S = 0.2  # lighthouse_core.c: the system status (bsReceive ...) every fifth second
UART_FRAME_US = 12 * 10 / 230400 * 1e6
"""A frame's time on the deck's UART: 12 bytes at 230400 baud (lighthouse_core.c), one after
another, so the frames of one sweep reach the pulse processor about 0.52 ms apart, as the
dataset's logged times show (LH2 and LH1 alike), though the FPGA saw them within 20 us."""
BODY_RADIUS_M = 0.06  # a Crazyflie 2.1 with its decks, seen from a station: a sphere around it
FPGA_TICK_AT_ZERO = {DATASET_BUILD: 0, FIRMWARE_RELEASE: 0x2715A3}
"""The LH2 deck's FPGA counter (24 MHz ticks, unwrapped) at the simulation's zero, per build.
It counts from the FPGA's boot, whatever the rotors' phases. The dataset build's deck starts it
with station 0's rotor at zero, as its logs always had it; 2026.08's pulse processor boots with
channel 0's stored block at rotor zero tick 0 (pulse_processor_v2.c's zeroed ``v2.blocks``) and
pairs a first block whose rotor zero is within 10 ticks of it into angles of nothing, which a
real deck meets in about one boot of 800000, so its counter starts elsewhere."""


def shadowed(origin: np.ndarray, sensors: np.ndarray, others: list[np.ndarray],
             radius: float = BODY_RADIUS_M) -> np.ndarray:
    """Which sensors another body hides from a station: their ray from the station's origin
    passes within ``radius`` of the other body's centre before reaching them."""
    hidden = np.zeros(len(sensors), bool)
    rays = sensors - origin
    length2 = np.einsum("ij,ij->i", rays, rays)
    for centre in others:
        t = np.clip(((centre - origin) @ rays.T) / length2, 0.0, 1.0)
        nearest = origin + t[:, None] * rays
        hidden |= (np.linalg.norm(nearest - centre, axis=1) < radius) & (t < 1.0)
    return hidden


@dataclass
class Noise:
    angle_std_rad: float = 0.0
    occlusion_prob: float = 0.0  # chance a sensor misses a sweep
    sync_loss_prob: float = 0.0  # LH1: chance a station's sweep is lost for every sensor

    @classmethod
    def measured(cls, system_type: int) -> "Noise":
        """The sweep-angle noise that reproduces the real deck's stationary jitter (Table III),
        fitted on the shared lh1/lh2_crossingBeam_jitter recordings re-staged in the mock
        (``bench/mock_fidelity.py``), and for LH1 the share of a station's sweeps missing for
        all four sensors at once in the shared LH1 crossing-beam logs (42 of 18106, a sync
        pulse missed): what a scene naming no noise of its own gets."""
        return cls(MEASURED_ANGLE_STD_RAD[system_type], 0.0, MEASURED_SYNC_LOSS[system_type])


MEASURED_ANGLE_STD_RAD = {LH1: 1.2e-4, LH2: 2.3e-5}
MEASURED_SYNC_LOSS = {LH1: 0.0023, LH2: 0.0}  # LH2 stations send no sync pulse


class LighthouseDeck:
    replaying = False  # whether its frames play a recording (never skipped: see ..playback)

    def __init__(self, truth: SystemConfig, memory: LighthouseMemory, noise: Noise,
                 rng: np.random.Generator, emit, on_estimate, build: str = DATASET_BUILD,
                 max_n_bs: int = DEFAULT_MAX_N_BS):
        if build not in BUILDS:
            raise ChoiceError(f"firmware build {build!r}: one of {', '.join(BUILDS)}")
        self.build = build
        self._fpga_tick0 = FPGA_TICK_AT_ZERO[build]
        # 2026.08: its Lighthouse core; measurement_sink(t_us, m) takes what it enqueues (the
        # estimator), kalman_pose() the filter's (position, rotation) for its yaw error
        self.core = LighthouseCoreV2(max_n_bs, self._enqueue, lambda: self.kalman_pose()) \
            if build == FIRMWARE_RELEASE else None
        self.measurement_sink = lambda t_us, m: None
        self.kalman_pose = lambda: None
        self._now_us = 0
        self.truth = LighthouseSystem.from_config(truth)
        self.memory = memory
        self.noise = noise
        self.rng = rng
        self._angles_cache: dict = {}  # (station, sweep) -> (pose key, true angles)
        self.emit = emit  # emit(event name, t_us, payload)
        self.logs = lambda event: True  # whether an emitted event is kept (the uSD deck's config)
        self.on_estimate = on_estimate  # on_estimate(position, delta)
        self.system_type = truth.system_type
        self.method = 1  # lighthouse.method: the firmware's default feeds the sweeps to the EKF
        self.sweep_sink = None  # method 1: where sweep angles go (the EKF)
        self.lh2_max_rate_hz = 50  # lighthouse.lh2maxRate
        self.status = 0
        self.last_frame_s = -np.inf
        self.received = 0  # lighthouse.bsReceive: stations decoded in the last status interval
        self._received_ws = 0
        self._next_status_s = 0.0
        self._memory_seen = -1
        self._onboard = None
        self._live = None
        self.others = lambda: []  # the positions of the room's other bodies (a swarm), now
        self.angle_stream = None  # angle_stream(t_us, station, raw): the localization service's
        # sweep-angle streams (crtp_localization_service.c), given every station frame
        # pulse_processor: IDEAL feeds ideal sweep angles to the pipeline; a processor of frames
        # simulates the FPGA's frames and runs it (LH1: lhlink.estimate.pulse_v1)
        self.pulse_processor: PulseProcessorSpec = IDEAL
        self._processor = None
        self._frames: list = []  # (t_us, n, frame, logged) due to reach the pulse processor
        self._uart: deque = deque()  # (frame, logged) on the UART, frame.t_us when it is through
        self._uart_free_us = 0.0  # when the UART is done with the frames before
        self._v1: PulseProcessorV1 | None = None
        self._lh1_waiting: dict = {}  # LH1: station -> (t_us, station, raw) awaiting axis 2
        self._frame_seq = 0
        self._recent: list = []  # triggered estimates of the last DIAGONAL_MEMORY_MS
        self._cf_us = None
        # the firmware's corrected angle per sensor, station and sweep (zeroed memory at boot)
        self._slots = np.zeros((N_SENSORS, MAX_STATIONS, 2), np.float32)
        stations = self.truth.stations
        if self.truth.system_type == LH1:
            self._period = {s: 1 / LH1_FRAME_HZ for s in stations}
            self._next = {s: k / (2 * LH1_FRAME_HZ) for k, s in enumerate(stations)}
        else:
            self._period = {s: CYCLE_PERIODS[s] / (TICKS_PER_US * 1e6) for s in stations}
            self._next = {s: 0.0037 * k for k, s in enumerate(stations)}
        # the frame level: per station, when its rotor (LH2) or turn (LH1) started, and which
        # sweep fires next
        self._zero = dict(self._next)
        self._sweep = {s: 0 for s in stations}
        self._roles = sorted(stations)[:2]  # LH1: the master (the firmware's station 0), the slave

    def onboard(self) -> LighthouseSystem:
        """What the Crazyflie knows: the Lighthouse memory, reloaded when it changes."""
        if self._memory_seen != self.memory.changed or self._onboard is None:
            geos = {i: g for i, g in enumerate(self.memory.geometries) if g.valid}
            cals = {i: c for i, c in enumerate(self.memory.calibrations) if c.valid}
            self._onboard = LighthouseSystem.from_config(SystemConfig(self.system_type, geos, cals))
            self._live = LiveCrossingBeam(self._onboard, self.lh2_max_rate_hz, rng=self.rng)
            self._memory_seen = self.memory.changed
            if self.core is not None:
                self.core.set_system(self._onboard, *self.valid_bitmaps())
        return self._onboard

    def available_bitmap(self) -> int:
        """``lighthouse.bsAvailable``: every station the build keeps for LH2 (lighthouseCoreInit,
        lighthouseUpdateSystemType), the two of LH1 once a frame came with that system set."""
        if self.system_type == LH1 and self.last_frame_s > -np.inf:
            return 0b11
        return (1 << self.memory.stations) - 1

    def valid_bitmaps(self) -> tuple[int, int]:
        geo = sum(1 << i for i, g in enumerate(self.memory.geometries) if g.valid)
        cal = sum(1 << i for i, c in enumerate(self.memory.calibrations) if c.valid)
        return geo, cal

    def next_time(self) -> float:
        return min(self._next.values(), default=np.inf)

    def resume(self, t_s: float, now_us: int) -> None:
        """After the Crazyflie rested (not fired meanwhile): each station's next frame the first
        one due from ``t_s`` on, on its own grid; what was in flight when it stopped is dropped.
        The stations were there throughout: still receiving, no sync frame for the gap."""
        for station, due in self._next.items():
            if due < t_s:
                period = self._period[station]  # (LH2: its rotor's; LH1: its turn's)
                skipped = math.ceil((t_s - due) / period) * period
                self._next[station] += skipped
                self._zero[station] += skipped
        self._frames.clear()
        self._uart.clear()
        self._lh1_waiting.clear()
        self.last_frame_s = t_s
        if self.core is not None:
            self.core.resume(now_us // 1000)

    def fire(self, t_s: float, cf_us, body) -> None:
        """The next due station frame: raw angles at the body's true pose, then the onboard pipeline."""
        station = min(self._next, key=self._next.get)
        frame_level = self.pulse_processor.frames
        lh1 = self.truth.system_type == LH1
        zero_s, part = self._zero[station], self._sweep[station]  # the frame level's sweep
        if frame_level:
            self._next_sweep(station, lh2=not lh1)
        else:
            self._next[station] += self._period[station]
        raw = np.full((N_SENSORS, 2), np.nan, np.float32)
        # at the frame level, the pose when the sweep is due to reach the deck (fired earlier)
        due_s = self._due_s(station, zero_s, part) if frame_level else t_s
        position, attitude = body.position(due_s), body.attitude(due_s)
        true = self._true_angles(station, position, attitude, (part,) if frame_level else (0, 1))
        for sweep in (part,) if frame_level else (0, 1):
            angle = self._at_hits(true[sweep], station, zero_s, sweep, body) \
                if frame_level else true[sweep]
            raw[:, sweep] = angle + self.rng.normal(0, self.noise.angle_std_rad, N_SENSORS) \
                if self.noise.angle_std_rad else angle
        if self.noise.occlusion_prob:
            raw[self.rng.random((N_SENSORS, 2)) < self.noise.occlusion_prob] = np.nan
        if self.noise.sync_loss_prob and lh1 and not frame_level:  # (frames: a lost flash)
            raw[:, self.rng.random(2) < self.noise.sync_loss_prob] = np.nan
        others = self.others()
        sensors = position + SENSOR_POSITIONS_M.astype(float) @ attitude.T if others else None
        if others:
            raw[shadowed(self.truth.origins[station].astype(float), sensors, others)] = np.nan
        if self.system_type != self.truth.system_type:
            if self.core is not None:  # frames the processor makes nothing of
                self._core_frame(cf_us(t_s))
            return  # the deck cannot decode the other system's light
        if np.isfinite(raw).any() and station < self.memory.stations:
            self._received_ws |= 1 << station
        self.last_frame_s = t_s
        if not frame_level:
            self.feed(cf_us(t_s), station, raw)
            return
        self._cf_us = cf_us
        if lh1:
            self._lh1_period(zero_s, part, station, raw, cf_us, sensors, others)
        else:
            zero_tick = int(round(zero_s * 24e6)) + self._fpga_tick0
            for frame in fpga.revolution_frames(raw, station, zero_tick,
                                                cf_us(zero_s), self.rng, (part,)):
                self._push_frame(frame, True)
        self._process_frames(cf_us(t_s))

    def _next_sweep(self, station: int, lh2: bool) -> None:
        """At the frame level a station fires once per sweep, before its earliest hit (frames
        reach the pulse processor in time order), with the pose when the sweep is due
        (``_due_s``). LH2: the rotor's true period per channel (pulse_processor_v2.c), its
        sweeps hitting from 1/8 and from 11/24 of it on (a sensor 75 degrees off the station's
        axis, the edge of its view); LH1: the two periods of a station's turn, at their
        flashes."""
        period = CYCLE_PERIODS[station] / 24e6 if lh2 else self._period[station]
        if self._sweep[station] == 0:
            self._sweep[station] = 1
            self._next[station] = self._zero[station] + (period * 11 / 24 if lh2 else period / 4)
        else:
            self._sweep[station] = 0
            self._zero[station] += period
            self._next[station] = self._zero[station] + (period / 8 if lh2 else 0.0)

    def _at_hits(self, angles: np.ndarray, station: int, zero_s: float, sweep: int, body) -> np.ndarray:
        """A sweep's angles with each sensor where it was when the sweep reached it (a moving
        deck: the sweep takes up to a few ms across it, and its hits come a few ms apart)."""
        if body.still:
            return angles
        if self.truth.system_type == LH1:
            hit_s = self._flash_s(station, zero_s, sweep) + \
                (fpga_lh1.AXIS_TICKS / 4 + angles * fpga_lh1.AXIS_TICKS / (2 * np.pi)) / 24e6
        else:
            hit_s = zero_s + fpga.sweep_offsets(np.stack([angles, angles], 1), station)[:, sweep] / 24e6
        hit_s = np.where(np.isfinite(hit_s), hit_s, self._due_s(station, zero_s, sweep))
        sensors = np.array([body.position(t) + body.attitude(t) @ SENSOR_POSITIONS_M[k].astype(float)
                            for k, t in enumerate(hit_s)])
        return measurement.angle(sensors, np.zeros(3), self.truth, station, sweep, dtype=np.float64)

    def _due_s(self, station: int, zero_s: float, sweep: int) -> float:
        """When a sweep mostly reaches the deck: LH2 a third or two thirds into its rotor's
        revolution, LH1 a quarter period after its flash (its angle 0)."""
        if self.truth.system_type == LH1:
            return self._flash_s(station, zero_s, sweep) + fpga_lh1.AXIS_TICKS / 4 / 24e6
        return zero_s + (1 + sweep) / 3 * CYCLE_PERIODS[station] / 24e6

    def _flash_s(self, station: int, turn_s: float, axis: int) -> float:
        """LH1: when the flash that starts ``station``'s sweep of ``axis`` comes."""
        return turn_s + axis * fpga_lh1.FRAME_LENGTH / 24e6 + \
            self._roles.index(station) * fpga_lh1.SYNC_SEPARATION / 24e6

    def _push_frame(self, frame: Frame, logged: bool) -> None:
        """A frame as the FPGA has it (``t_us``: when its pulse ended); ``_process_frames`` takes
        it over the UART to the pulse processor."""
        self._frame_seq += 1
        heapq.heappush(self._frames, (frame.t_us, self._frame_seq, frame, logged))

    def _lh1_period(self, turn_s: float, axis: int, station: int, raw: np.ndarray, cf_us, sensors,
                    others) -> None:
        """The FPGA's frames of the LH1 period in which ``station`` sweeps ``axis`` (its turn
        started at ``turn_s``), each frame due at the pulse processor when the UART has carried
        it."""
        roles = self._roles
        seen = np.ones((2, len(roles), N_SENSORS), bool)
        if self.noise.sync_loss_prob:  # a lost flash costs its station one sweep (pulse_v1), and
            # every period has two flashes for one sweep
            seen[self.rng.random((2, len(roles))) < self.noise.sync_loss_prob / 2] = False
        for k, s in enumerate(roles if others else ()):
            seen[:, k] &= ~shadowed(self.truth.origins[s].astype(float), sensors, others)
        for p in fpga_lh1.station_turn(int(round(turn_s * 24e6)), roles.index(station), len(roles),
                                       raw, seen, self.rng, (axis,)):
            ends_us = int(round(cf_us(p.tick / 24e6) + p.width / TICKS_PER_US))
            self._push_frame(Frame(p.sensor, None, 0, p.tick & MASK, ends_us, p.width), p.logged)

    def _process_frames(self, now_us: int) -> None:
        """The frames due by now, through the pulse processor (:meth:`_new_processor`). Build
        2021: logged as ``lhUartFrame`` events, its angle sets are what the pipeline gets and
        its crossing-beam trigger makes the estimates; 2026.08: each frame one pass of the
        core's loop, the station the processor completes going to the core."""
        if self.truth.system_type == LH1:
            self._v1 = self._v1 or PulseProcessorV1()
        else:
            onboard = self.onboard()  # (2026.08: the core learns of a memory write here)
            if self._processor is None:
                self._processor = self._new_processor()
            elif self.core is None and self._processor.system is not onboard:
                # 2021: renewed for what the memory holds now (its trigger reads it); 2026.08
                # keeps its processor across memory writes, as the firmware does
                previous = self._processor
                self._processor = self._new_processor()
                self._processor.latest_ts = previous.latest_ts
        p = self._processor
        # clearStaleAnglesAfterTimeout, once a frame: 2026.08's processor does it itself
        # (handleAngles); for a 2021 port feeding the core, the deck does it here
        clear_stale = self.truth.system_type == LH2 and not isinstance(p, PulseProcessorV2)
        while self._frames and self._frames[0][0] <= now_us:  # hit by now: onto the UART
            _, _, frame, logged = heapq.heappop(self._frames)
            self._uart_free_us = max(frame.t_us, self._uart_free_us) + UART_FRAME_US
            frame.t_us = int(round(self._uart_free_us))
            self._uart.append((frame, logged))
        while self._uart and self._uart[0][0].t_us <= now_us:
            frame, logged = self._uart.popleft()
            if self.core is not None:  # 2026.08: no lhUartFrame; the core's loop around the frame
                self.core.frame(frame.t_us // 1000, frame.sensor, frame.width)
                if clear_stale:
                    self.core.result.clear_stale(frame.t_us)
            elif logged:
                self.emit("lhUartFrame", frame.t_us, fpga.uart_payload(frame))
            if self.truth.system_type == LH1:
                sweep = self._v1.feed(frame.sensor, frame.ts, frame.width)
                if sweep is not None:
                    self._lh1_sweep(sweep, frame.t_us)
                continue
            done = len(p.out)
            p.feed(frame)
            for fired in p.out[done:]:
                if self.method == 0 and self.core is None:
                    self._estimate_from(fired)
            p.out.clear()
            if self.core is not None:
                self.core.frame_done(frame.t_us // 1000)

    def _new_processor(self):
        """The pulse processor on the FPGA's frames (``pulse_v2.lh2_processor``): the deck's
        build's entry of the scene's processor's name (the registry), handing each
        completed station's raw angles to :meth:`feed`. Build 2021:
        :class:`~lhlink.estimate.frames.PulseProcessor` (its own crossing-beam trigger drives
        method 0). Build 2026.08: :class:`~lhlink.estimate.pulse_v2.PulseProcessorV2` for the
        core's ``n_bs`` stations, writing every station it completes into the core's result
        struct and reporting the last of a frame's; a name 2026.08 has no entry of
        (``relaxed``, ``three-sensor``) keeps its 2021 port, whose angles reach the core through
        :meth:`feed`."""
        spec = self.pulse_processor
        if not spec.applies_to(LH2, self.build):
            try:
                spec = registry.pulse_processor(spec.name, LH2, self.build)
            except ChoiceError:
                pass  # no such reading of this build's frames: the 2021 port, as named
        core = self.core
        return lh2_processor(self.onboard(), spec,
                             lambda ch, t_us, raw: self.feed(t_us, ch, raw, live=False),
                             core.n_bs if core is not None else DEFAULT_MAX_N_BS,
                             core.result if core is not None else None)

    def _lh1_sweep(self, sweep: Sweep, t_us: int) -> None:
        """A sweep from the LH1 pulse processor: a station's angles go on when its second axis
        comes (``usePulseResult``); a first axis whose second never came goes on alone."""
        station = self._roles[sweep.station]
        waiting = self._lh1_waiting.pop(station, None)
        if sweep.axis == 0 and waiting is not None:
            self.feed(*waiting)
            waiting = None
        raw = waiting[2] if waiting is not None else np.full((N_SENSORS, 2), np.nan, np.float32)
        for sensor, angle in sweep.angles.items():
            raw[sensor, sweep.axis] = angle
        if sweep.axis == 0:
            self._lh1_waiting[station] = (t_us, station, raw)
        else:
            self.feed(t_us, station, raw)

    def _estimate_from(self, fired: Trigger) -> None:
        """The triggered estimate, computed as the offline replay does (with the recent ones:
        a three-sensor estimate is corrected by the last four-sensor one)."""
        t_us = fired.t_us
        if self.pulse_processor.diagonals:  # only it looks back; the others need one
            self._recent = [e for e in self._recent if t_us - e.t_us <= DIAGONAL_MEMORY_MS * 1000]
            self._recent.append(fired)
        else:
            self._recent = [fired]
        est = estimate_triggered(self._recent, self.onboard(), self.pulse_processor)
        if len(est.t_ms) and est.t_ms[-1] == t_us / 1000:
            self._estimate(t_us, est.position[-1], float(est.delta[-1]))

    def _true_angles(self, station: int, position: np.ndarray, attitude: np.ndarray,
                     sweeps=(0, 1)) -> dict:
        """The station's angles of ``sweeps`` at each sensor (by sweep); a pose held still
        reuses the last ones."""
        key = (position.tobytes(), attitude.tobytes())
        angles = {}
        for sweep in sweeps:
            seen = self._angles_cache.get((station, sweep))
            if seen is None or seen[0] != key:
                sensors = position + SENSOR_POSITIONS_M.astype(float) @ attitude.T
                seen = self._angles_cache[station, sweep] = (key, measurement.angle(
                    sensors, np.zeros(3), self.truth, station, sweep, dtype=np.float64))
            angles[sweep] = seen[1]
        return angles

    def feed(self, t_us: int, station: int, raw: np.ndarray, live: bool = True,
             returns: bool = False) -> np.ndarray | None:
        """Onboard processing of one station frame; with ``returns``, its corrected angles (NaN
        where missed).

        With ``live`` the crossing beam follows the firmware's arrival rule and corrects the
        angles itself; the frame level's processor triggers its own estimates. So the angles
        are corrected here only for the log's lhAngle events (the hot path of an idle mock
        skips it) and for replay sources, which estimate per recorded cycle (``feed_cycle``)
        from the angles returned.
        """
        if station >= self.memory.stations:
            return None  # a channel past the build's: the pulse processor drops it (handleAngles)
        if self.angle_stream is not None:  # calibration alone will do: before the geometry check
            self.angle_stream(t_us, station, raw)
        onboard = self.onboard()
        if self.core is not None:
            self._feed_core(t_us, station, raw, frames=not live)
            return None
        if not onboard.valid[station]:
            self.status = 1
            return None
        self.status = 2
        corrected = None
        seen = ~np.isnan(raw)
        both = seen.all(axis=1)
        logged = self.logs("lhAngle")
        if returns or logged or self.system_type == LH1:  # LH1: the slots a lone sweep logs
            corrected = np.full_like(raw, np.nan)
            if both.any():
                calib = np.broadcast_to(onboard.calibrations[station], (int(both.sum()), 2, 7))
                corrected[both] = correct(raw[both], calib, self.system_type)
                self._slots[both, station] = corrected[both]
        if logged:
            # the dataset's LH1 firmware logs a sweep seen without its partner too, uncorrected:
            # its correctedAngle is what the slot last held (LH2's logs hold pairs only)
            lone_logged = self.system_type == LH1
            for sensor in np.flatnonzero(both | (seen.any(axis=1) & lone_logged)):
                for sweep in np.flatnonzero(seen[sensor]):
                    self.emit("lhAngle", t_us, (int(sensor), station, int(sweep),
                                                float(raw[sensor, sweep]),
                                                float(self._slots[sensor, station, sweep])))
        if self.method == 1 and self.sweep_sink is not None:
            for sensor, sweep in zip(*np.nonzero(~np.isnan(raw))):
                self.sweep_sink(t_us / 1000, station, int(sensor), int(sweep), float(raw[sensor, sweep]))
        elif live and self.method == 0:
            est = self._live.feed(t_us / 1000, station, raw)
            if est is not None:
                self._estimate(t_us, est.position, est.delta)
        return corrected

    def _feed_core(self, t_us: int, station: int, raw: np.ndarray, frames: bool) -> None:
        """2026.08: a station's raw angles through its Lighthouse core. At the frame level the
        processor's frame is the core's (:meth:`_process_frames`); without frames the station's
        sweeps arrive as one frame of their own."""
        core = self.core
        core.method = self.method
        core.throttle.max_rate = self.lh2_max_rate_hz
        core.system_type = self.system_type
        self._now_us = t_us
        if frames:
            if isinstance(self._processor, PulseProcessorV2):  # its angles are in core.result
                core.pulse_result(station, SWEEP_ID_SECOND, t_us // 1000)
            else:
                core.on_angles(station, t_us, raw)
            return
        core.frame(t_us // 1000)
        if self.system_type == LH2:  # pulse_processor_v2.c's rule (LH1's processor has none)
            core.result.clear_stale(t_us)
        if (~np.isnan(raw).any(axis=1)).any():  # a station no sensor saw whole gives no result
            core.on_angles(station, t_us, raw)
        core.frame_done(t_us // 1000)

    def _core_frame(self, t_us: int) -> None:
        """2026.08: a frame that gives no angles still passes the core's loop."""
        self.core.system_type = self.system_type
        self.core.frame(t_us // 1000)
        self.core.frame_done(t_us // 1000)

    def _enqueue(self, m: Measurement) -> None:
        """estimatorEnqueue: the measurement's event (estimator.c fires it whatever the queue
        does), then the estimator."""
        event, payload = trigger(m)
        self.emit(event, self._now_us, payload)
        self.measurement_sink(self._now_us, m)

    def feed_cycle(self, t_us: int, stations: list[int], state: np.ndarray) -> None:
        """A whole processing cycle of corrected angles ``(sensor, 2 stations, 2 sweeps)``."""
        pos, delta, ok = crossing_beam.estimate(state[None], self.onboard(), tuple(stations))
        if ok[0]:
            self._estimate(t_us, pos[0], float(delta[0]))

    def _estimate(self, t_us: int, position, delta: float) -> None:
        self.emit("lhCrossingBeam", t_us, (*[float(v) for v in position], float(delta)))
        self.on_estimate(np.asarray(position, float), delta)

    def update_status(self, t_s: float, cf_us=None) -> None:
        if (self._frames or self._uart) and self._cf_us is not None:
            self._process_frames(self._cf_us(t_s))
        if self.core is not None:
            if cf_us is not None:
                self.core.idle(cf_us(t_s) // 1000)
            return
        if t_s >= self._next_status_s:
            self.received, self._received_ws = self._received_ws, 0
            self._next_status_s = t_s + STATUS_INTERVAL_S
        if t_s - self.last_frame_s > RECEIVING_TIMEOUT_S:
            self.status = 0

