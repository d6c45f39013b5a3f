"""The paper's recording protocol, as one command.

Check the decks, battery and Lighthouse; set the estimation method and reset
the EKF; start uSD logging; switch the active-marker LEDs on (the clock-sync
event); record for a while, fly the sweeping pattern or random set points with the
high-level commander, or run the user's own cflib flight (a ``fly(cf)``
function, with ``MotionCommander`` or anything else); LEDs off; stop logging; download the log (and,
from the mock, its motion capture) into the output folder as the next free
``logNN``; write ``session.json``. Whatever happens, the Crazyflie is left
with logging stopped and LEDs off when it can be reached, and what was
recorded is kept. Waits follow the Crazyflie's own clock (from a log block),
so a session behaves the same against a mock running faster than real time.
"""
from __future__ import annotations

import datetime
import json
import os
import runpy
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Union

import numpy as np

from lhlink.protocol import output, system_config
from lhlink.protocol import recording
from lhlink.protocol.crtp import Mem
from lhlink.protocol.errors import OutputError, excerpt
from lhlink.protocol.firmware import (ACTIVE_MARKER_OFF, ACTIVE_MARKER_ON, CROSSING_BEAM,
                                     DECK_PARAMS, LIGHTHOUSE_METHODS, LIGHTHOUSE_STATUS)

from . import base_stations, download, usd
from ..errors import LhlinkError
from .link import Device, DeviceError
from .telemetry import Stream

MIN_BATTERY_V = 3.6
TAKEOFF_S = 2.0
LAND_S = 2.5
LANDED_WAIT_S = 3.0  # the supervisor's is-flying hysteresis (2 s), and a margin
SUPERVISOR_IS_FLYING = 0x0010  # supervisor.info (supervisor.c)
LIGHTHOUSE_SETTLE_MS = 3000


@dataclass
class SessionOptions:
    out: Path
    duration_s: float | None = None  # record (or fly) this long; None: fly the pattern once
    method: str = CROSSING_BEAM  # lighthouse.method by name (LIGHTHOUSE_METHODS)
    fly: Union[str, Callable, None] = None  # None, "sweep", "random" or a function fly(cf)
    velocity_m_s: float = 0.25
    mocap: str = "auto"  # "auto": the mock's simulated motion capture, when it has one
    box: tuple = ((-0.6, -0.6, 0.5), (0.6, 0.6, 1.4))
    height_m: float = 1.0
    min_battery_v: float = MIN_BATTERY_V
    seed: int = 0
    offset: tuple = (0.0, 0.0, 0.0)  # added to every set point of the pattern (a swarm's member)
    group_mask: int = 0  # the high-level commander's group: 0, every Crazyflie (cflib's ALL_GROUPS)


def pattern(kind: str, box, rng: np.random.Generator, count: int = 12) -> list[np.ndarray]:
    """Set points: the paper's sweeping pattern (rows across the box at two heights) or random."""
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    if kind == "random":
        return [lo + rng.random(3) * (hi - lo) for _ in range(count)]
    points = []
    for k, z in enumerate(lo[2] + (hi[2] - lo[2]) * np.array([0.3, 0.8])):
        for j, y in enumerate(np.linspace(lo[1], hi[1], 4)):
            xs = (lo[0], hi[0]) if (j + k) % 2 == 0 else (hi[0], lo[0])
            points += [np.array([xs[0], y, z]), np.array([xs[1], y, z])]
    return points


PATTERNS = ("sweep", "random")


def load_flight(path: Path | str) -> Callable:
    """The ``fly(cf)`` function of a Python file: a flight a session runs while it records.

    ``cf`` is the connected cflib ``Crazyflie``; the function flies (for instance with
    ``cflib.positioning.motion_commander.MotionCommander(cf)``) and returns once landed.
    """
    try:
        names = runpy.run_path(str(path))
    except OSError:
        raise
    except Exception as e:
        raise LhlinkError(f"{path}: the flight script fails to load: {type(e).__name__}: {e}") from None
    fly = names.get("fly")
    if not callable(fly):
        raise LhlinkError(f"{path}: defines no fly(cf) function")
    return fly


def preflight(device: Device) -> None:
    """Refuse to record without the decks, the card, or the parameters a session sets."""
    device.require(params=list(DECK_PARAMS.values()) + ["usd.canLog", "usd.logging", "activeMarker.mode",
                                                  "lighthouse.method"],
                   logs=["pm.vbat", "lighthouse.status", "stateEstimate.x"],
                   memories=[Mem.TYPE_USD])
    missing = [name for name, p in DECK_PARAMS.items() if int(device.get(p)) != 1]
    if missing:
        raise DeviceError(f"{device.uri}: deck missing: {', '.join(missing)}")
    if not int(device.get("usd.canLog")):
        raise DeviceError(f"{device.uri}: the uSD deck cannot log (usd.canLog is 0): check the "
                          "card and its config.txt")


def check_writable(out: Path) -> None:
    """Refuse an output folder that cannot take files, or whose ``session.json`` a session
    could not be added to, before anything is recorded into it (a recording that cannot be
    saved is lost)."""
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".lhlink-write-test-"):
            pass
    except OSError as e:
        raise LhlinkError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    try:
        _sessions(Path(out) / recording.SESSIONS)
    except LhlinkError as e:
        raise LhlinkError(f"{e}; move it aside to record here") from None


def run_session(device: Device, options: SessionOptions, stop: threading.Event | None = None,
                say=lambda text: None, progress=None, on_clock=None, sync=None,
                abort: threading.Event | None = None) -> dict:
    """Record one session into ``options.out``; returns what ``session.json`` gets.

    ``stop`` ends the recording (the Crazyflie is left safe, the log downloaded);
    ``abort`` (a second Ctrl-C) also skips or stops the download: the record then
    names the log left on the card (``left_on_card``) and what was fetched of it.

    ``progress`` makes byte progress bars for the downloads; ``on_clock(ms)``,
    if given, hears the Crazyflie's clock while recording. ``sync(step)``, if
    given, is called once the checks passed (``"checked"``, before logging
    starts), once the LEDs are on (``"recording"``) and before each set point of
    a pattern (``"set point"``): a swarm's sessions wait there for each other. Raising ``LhlinkError`` from it abandons the session
    (after ``"checked"``: the recording stops and what was logged is kept).
    """
    stop = stop or threading.Event()
    out = Path(options.out)
    check_writable(out)
    number = recording.next_free_number(out)
    fly_name = getattr(options.fly, "__name__", options.fly)
    record = {"uri": device.uri, "method": options.method, "fly": fly_name,
              "velocity_m_s": options.velocity_m_s if options.fly else None,
              "protocol_version": device.cf.platform.get_protocol_version(),
              "parameters_set": {}, "files": {}}
    preflight(device)
    params = record["parameters_set"]

    def set_param(name, value):
        params[name] = device.set(name, value)

    logging_started = leds_on = flying = False
    left_safe = None  # whether the Crazyflie was left safe, once that was tried
    started = threading.Event()  # the recording clock runs once the LEDs are on
    heard = (lambda t_ms: on_clock(t_ms) if started.is_set() else None) if on_clock else None
    try:
        names = ["pm.vbat", "lighthouse.status", "stateEstimate.x", "stateEstimate.y",
                 "stateEstimate.z"] + (["supervisor.info"] if device.has_log("supervisor.info")
                                       else [])
        with Stream(device, names, period_ms=50, on_sample=heard) as tele:
            lh = _lighthouse_settled(tele)
            vbat = tele.values["pm.vbat"]
            if vbat < options.min_battery_v:
                raise DeviceError(f"{device.uri}: battery at {vbat:.2f} V, below "
                                  f"{options.min_battery_v:.2f} V: charge it first")
            if lh != 2:
                raise DeviceError(f"{device.uri}: Lighthouse is {LIGHTHOUSE_STATUS.get(lh, lh)}: "
                                  "check the base stations and the uploaded geometry")
            record.update(system_type=int(device.get("lighthouse.systemType")), battery_start_v=vbat)
            set_param("lighthouse.method", LIGHTHOUSE_METHODS[options.method])
            if device.has_param("kalman.resetEstimation"):
                set_param("kalman.resetEstimation", 1)
            if int(device.get("activeMarker.mode")) != ACTIVE_MARKER_OFF:
                # the clock sync is the LEDs switching on: they must be off before it (the
                # current firmware boots with them lit, in its Qualisys marker mode)
                set_param("activeMarker.mode", ACTIVE_MARKER_OFF)
            if sync:
                sync("checked")
            record.update(start=_now())
            usd.start_logging(device)
            logging_started = True
            set_param("activeMarker.mode", ACTIVE_MARKER_ON)
            leds_on = True
            say(f"recording ({'flying ' + fly_name if options.fly else 'stationary'}); "
                "Ctrl-C to stop")
            started.set()
            _wait_for_the_others(sync, "recording", stop, say)
            if options.fly and not stop.is_set():
                flying = True
                _fly(device, tele, options, stop, say, sync)
                flying = False
            else:
                _hold(tele, options, stop)
            record.update(battery_end_v=tele.values.get("pm.vbat"))
    except DeviceError as e:
        left_safe = _leave_safe(device, flying, leds_on, logging_started, say)
        if not left_safe and logging_started:
            state = "flying, " if flying else ""
            raise DeviceError(f"{e}: the Crazyflie may still be {state}logging with its LEDs on; "
                              f"once it is back in reach, lhlink usd stop {device.uri}") from None
        raise
    finally:
        if left_safe is None:
            _leave_safe(device, flying, leds_on, logging_started, say)
        record.update(end=_now())
    name = recording.log_name(number)
    abort = abort or threading.Event()
    try:
        if abort.is_set():
            raise download.DownloadCancelled("stopped before the download")
        say(f"downloading {name}")
        result = download.download_log(device, out / name, progress=progress, say=say,
                                       cancel=abort)
    except download.DownloadCancelled:
        record.update(interrupted=True, left_on_card=name)
        _write_session(out, record)
        return record
    record["files"][name] = {"bytes": result.size, "crc": _crc_of(result.path), "crc_ok": True}
    if options.mocap == "auto":
        mocap_mem = device.memory(Mem.TYPE_SIM_MOCAP)
        if mocap_mem is not None and mocap_mem.size:
            chunks = bytearray()
            try:
                download.read_memory(device, mocap_mem, cancel=abort,
                                     sink=lambda offset, data: chunks.extend(data))
            except download.DownloadCancelled:
                say("motion capture not fetched (stopped)")
            else:
                mocap_name = recording.mocap_name(number)
                try:
                    output.write(out / mocap_name, bytes(chunks))
                    record["files"][mocap_name] = {"bytes": len(chunks)}
                except OutputError as e:  # the log is saved: say so and keep its record
                    say(f"motion capture not saved: {e}")
    config_path = out / recording.SYSTEM_CONFIG
    if not os.path.lexists(config_path):  # what the Crazyflie estimated with: the replays need it
        try:
            system_config.dump(base_stations.read(device), config_path)
        except DeviceError as e:
            say(f"could not save the Crazyflie's geometry: {e}")
    if stop.is_set():
        record["interrupted"] = True
    _write_session(out, record)
    return record


def _lighthouse_settled(tele: Stream, within_ms: float = LIGHTHOUSE_SETTLE_MS) -> int:
    """Lighthouse status, given a moment to start feeding the estimator (just after boot)."""
    end = tele.t_ms + within_ms
    while int(tele.values["lighthouse.status"]) != 2 and tele.t_ms < end:
        tele.next()
    return int(tele.values["lighthouse.status"])


def _hold(tele: Stream, options: SessionOptions, stop: threading.Event) -> None:
    end = tele.t_ms + 1000 * (options.duration_s if options.duration_s is not None else 10.0)
    tele.wait_until(end, stop)


def _fly(device: Device, tele: Stream, options: SessionOptions, stop, say, sync=None) -> None:
    """Fly the pattern (or the user's flight). With ``sync`` (a swarm), every set point waits
    for the other members to reach theirs, so the swarm moves in step whatever each link's
    delays: a member late by a fraction of a second would otherwise fly that far behind."""
    if callable(options.fly):
        try:
            options.fly(device.cf)  # the user's flight: it lands before it returns
        except DeviceError:
            raise
        except Exception as e:  # the session lands it (_leave_safe) and says so in one line
            raise DeviceError(f"{device.uri}: the flight script failed: {type(e).__name__}: {e}") \
                from None
        return
    hl = device.cf.high_level_commander
    rng = np.random.default_rng(options.seed)
    # any low-level setpoint (cflib sends a zero one when it closes a link) outranks the
    # high-level commander until the firmware is told the low-level stream has stopped
    device.cf.commander.send_notify_setpoint_stop()
    group = options.group_mask
    if group:  # the Crazyflie joins the group, and the commands are addressed to the group
        hl.set_group_mask(group)
    hl.takeoff(options.height_m, TAKEOFF_S, group_mask=group)
    if not tele.wait_until(tele.t_ms + 1000 * TAKEOFF_S, stop):
        return
    position = np.array([tele.values[f"stateEstimate.{a}"] for a in "xyz"])
    offset = np.asarray(options.offset, float)
    points = [p + offset for p in pattern(options.fly, options.box, rng)]
    k = 0
    # the flight ends on planned time (takeoff and the legs between set points, the same for
    # every member of a swarm, whose first legs from their own start positions differ by noise)
    planned_s = TAKEOFF_S
    while not stop.is_set():
        if k >= len(points):
            if not options.duration_s:
                break
            points += [p + offset for p in pattern(options.fly, options.box, rng)]
        target = points[k]
        k += 1
        if not _wait_for_the_others(sync, "set point", stop, say):
            break
        duration = max(float(np.linalg.norm(target - position)) / options.velocity_m_s, 1.0)
        hl.go_to(*target, 0.0, duration, group_mask=group)
        if not tele.wait_until(tele.t_ms + 1000 * duration, stop):
            break
        position = target
        planned_s += duration if k > 1 else 0.0
        if tele.values["pm.vbat"] < options.min_battery_v:
            say(f"battery at {tele.values['pm.vbat']:.2f} V: landing")
            break
        if options.duration_s and planned_s >= options.duration_s:
            break
    hl.land(0.0, LAND_S, group_mask=group)
    tele.wait_until(tele.t_ms + 1000 * LAND_S)
    _wait_until_landed(tele)


def _wait_until_landed(tele: Stream) -> None:
    """Wait until the supervisor no longer counts the Crazyflie as flying (it does for 2 s after
    the motors' last thrust). Closing the link before would lock it: cflib's close sends a
    low-level zero set point, which outranks the high-level commander's, so the commander's
    watchdog starves while the supervisor still sees a flight, and locks the Crazyflie until
    a reboot. Firmware without ``supervisor.info`` gets the whole wait."""
    end = tele.t_ms + 1000 * LANDED_WAIT_S
    while tele.t_ms < end:
        info = tele.values.get("supervisor.info")
        if info is not None and not int(info) & SUPERVISOR_IS_FLYING:
            return
        tele.next()


def _wait_for_the_others(sync, step: str, stop: threading.Event, say) -> bool:
    """A swarm's meeting point; False (and ``stop`` set) when the swarm broke up before it."""
    if sync is None:
        return True
    try:
        sync(step)
        return True
    except LhlinkError as e:
        say(f"stopping: {e}")
        stop.set()
        return False


def _leave_safe(device: Device, flying: bool, leds_on: bool, logging_started: bool, say) -> bool:
    """Land, LEDs off, logging off: each step tried whatever failed before it. False when a
    step failed (a lost link: none is tried, the session's error says what is left to do)."""
    steps = []
    if flying:
        steps.append(("landing", lambda: _land(device)))
    if leds_on:
        steps.append(("switching the LEDs off",
                      lambda: device.set("activeMarker.mode", ACTIVE_MARKER_OFF)))
    if logging_started:
        steps.append(("stopping logging", lambda: usd.stop_logging(device)))
    done = True
    for what, step in steps:
        if device.lost.is_set():
            return False
        try:
            step()
        except Exception as e:  # keep going: the next step may still reach the Crazyflie
            done = False
            if not device.lost.is_set():
                say(f"could not finish {what}: {e}")
    return done


def _land(device: Device) -> None:
    """Land after a failure mid-flight, and wait until down for the supervisor too: the link
    closes next, and cflib's zero set point at close would stop the motors in the air (or,
    once down, lock the Crazyflie while the supervisor still counts a flight)."""
    device.cf.high_level_commander.land(0.0, LAND_S)
    names = ["supervisor.info"] if device.has_log("supervisor.info") else ["pm.vbat"]
    with Stream(device, names, period_ms=50, name="lhlink-landing") as tele:
        tele.wait_until(tele.t_ms + 1000 * LAND_S)
        _wait_until_landed(tele)


def _crc_of(path: Path) -> str:
    return f"0x{int.from_bytes(path.read_bytes()[-4:], 'little'):08X}"


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def _write_session(out: Path, record: dict) -> None:
    """The folder's own session.json, rewritten whole with each session (never through a
    symlink)."""
    path = out / recording.SESSIONS
    output.write(path, _append_session(path, record), force=True)


def _sessions(path: Path) -> list:
    """The sessions ``session.json`` lists (none when there is no such file)."""
    if not path.exists():
        return []
    try:
        sessions = json.loads(path.read_text(encoding="utf-8"))["sessions"]
    except OSError as e:
        raise LhlinkError(f"{path}: cannot read ({e.strerror or e})") from None
    except (ValueError, TypeError, KeyError) as e:  # not JSON, not UTF-8, not a mapping
        raise LhlinkError(f"{path}: not a list of sessions ({type(e).__name__}: "
                          f"{excerpt(e)})") from None
    if not isinstance(sessions, list):
        raise LhlinkError(f"{path}: not a list of sessions")
    return sessions


def _append_session(path: Path, values: dict) -> str:
    """``session.json`` with a session added: it lists every session recorded into the folder,
    newest last. Should the file have been damaged meanwhile, it is left as it is and the
    error says what was recorded: the recording itself is kept."""
    try:
        sessions = _sessions(path)
    except LhlinkError as e:
        kept = list(values["files"])
        if values.get("left_on_card"):
            kept.append(f"{values['left_on_card']} still on the card")
        raise LhlinkError(f"{e}; the recording is kept ({', '.join(kept) or 'nothing'}) but not "
                          "listed there") from None
    return json.dumps({"sessions": sessions + [values]}, indent=2) + "\n"
