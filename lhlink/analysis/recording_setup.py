"""What a uSD ``config.txt`` lets lhlink compute from the recordings it makes, and the paper's set-up.

The firmware skips what it does not know; a recording made with a config
that lacks the LED sync event or the raw angles cannot be aligned or
replayed afterwards, and nothing says so until then. :func:`check` says so
before the recording, for the firmware build the Crazyflie runs: each build
links its own triggers (:data:`lhlink.protocol.events.BUILD_TRIGGERS`) and
logs its Lighthouse data in its own (:data:`~lhlink.protocol.events.LIGHTHOUSE_EVENTS`).
Log variables are checked against the one table lhlink has, 2026.08's (the
mock presents it on both builds).
"""
from __future__ import annotations

from dataclasses import dataclass

from lhlink.protocol import usdconfig
from lhlink.protocol.events import (BUILD_TRIGGERS, FIXED_FREQUENCY, LIGHTHOUSE_EVENTS,
                                    LighthouseEvents)
from lhlink.protocol.firmware import (BUILDS, CROSSING_BEAM, EKF, FIRMWARE_RELEASE,
                                      LIGHTHOUSE_METHODS, log_variable_names)
from lhlink.protocol.usdconfig import EventBlock, UsdConfig

from ..estimate import ekf_replay, replay_v2

_STATE = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z"]
_IMU = ["gyro.x", "gyro.y", "gyro.z", "acc.x", "acc.y", "acc.z"]


def paper_setup(method: str = CROSSING_BEAM, build: str = FIRMWARE_RELEASE) -> UsdConfig:
    """The paper's recording set-up in the triggers of firmware ``build``: 100 Hz state, delta
    and IMU, the LED sync event, what the replays of ``method`` read where that build logs it
    (:func:`_replay_needs`), the deck's raw frames where it has a trigger for them, and for the
    crossing beam its onboard estimates. On the dataset's build (2021) this is its
    ``config.txt``, or for ``"ekf"`` the Lighthouse part of ``config_kalman.txt``. On 2026.08
    the crossing beam's estimates are ``estPosition`` events with ``lighthouse.x/y/z/delta`` and
    the corrected angles they were computed from (``lighthouse.angle0x`` ... ``angle1y_3``), the
    EKF's sweeps ``estSweepAngle`` with its yaw errors ``estYawError``, and the 100 Hz samples
    hold ``sys.isFlying``, the flag its filter predicts with."""
    if method not in LIGHTHOUSE_METHODS:
        raise ValueError(f"method is {CROSSING_BEAM!r} or {EKF!r}, not {method!r}")
    if build not in BUILDS:
        raise ValueError(f"firmware is one of {', '.join(BUILDS)}, not {build!r}")
    lh = LIGHTHOUSE_EVENTS[build]
    periodic = ["lighthouse.delta", *_STATE, *_IMU]
    if lh.sweep_angles == replay_v2.SWEEPS:  # 2026.08's filter reads supervisorIsFlying()
        periodic.append(ekf_replay.IS_FLYING)
    blocks = [EventBlock(FIXED_FREQUENCY, periodic, 100, 1),
              EventBlock("activeMarkerModeChanged")]
    needs = _replay_needs(build, method)
    wanted: dict[str, list[str]] = {event: [] for event, _ in needs}  # event -> its variables
    if method == CROSSING_BEAM:
        wanted.setdefault(lh.crossing_beam, []).extend(lh.crossing_beam_variables)
    for event, variables in needs:
        wanted[event] += [v for v in variables if v not in wanted[event]]
    blocks += [EventBlock(event, variables) for event, variables in wanted.items()]
    if lh.frames is not None:
        blocks.append(EventBlock(lh.frames))
    return UsdConfig(buffer_size=2048, file_stem="log", enable_on_startup=False, blocks=blocks)


def _replay_needs(build: str, method: str) -> list[tuple[str, tuple[str, ...]]]:
    """What lhlink's offline replay of ``method`` reads from a log of ``build`` (each event, with
    the log variables it must carry), the first one required. The crossing beam: the raw sweep
    angles where the build logs them under that method (2021's ``lhAngle``,
    :mod:`lhlink.estimate.crossing_beam_replay`), else the crossing beam's own event with the
    corrected angles logged beside it (2026.08's ``estPosition``,
    :func:`lhlink.estimate.replay_v2.crossing_beam`). The EKF: the sweeps (and on 2026.08 the
    yaw errors the filter took, which the replay otherwise works out itself)."""
    lh = LIGHTHOUSE_EVENTS[build]
    if method == CROSSING_BEAM:
        if CROSSING_BEAM in lh.sweep_methods:
            return [(lh.sweep_angles, ())]
        return [(lh.crossing_beam, replay_v2.CROSSING_BEAM_ANGLES)]
    extra = [(replay_v2.YAW, ())] if lh.sweep_angles == replay_v2.SWEEPS else []
    return [(lh.sweep_angles, ())] + extra


@dataclass(frozen=True)
class Capability:
    name: str
    possible: bool
    needs: str  # what it takes from the config


def _logged(config: UsdConfig, build: str) -> dict[str, set[str]]:
    """What a Crazyflie on ``build`` logs with this config: each event it reads, with the
    variables it keeps (a skipped event's, and unknown variables, are gone)."""
    skipped = usdconfig.skipped(config, BUILD_TRIGGERS[build])
    known = log_variable_names()
    return {b.event: {v for v in b.variables if v in known}
            for b in config.blocks if b not in skipped
            and (b.event != FIXED_FREQUENCY or b.mode)}


def _fired_with(methods) -> str:
    """``lighthouse.method 1 (ekf)``: the methods under which a trigger fires."""
    return "lighthouse.method " + " or ".join(f"{LIGHTHOUSE_METHODS[m]} ({m})" for m in methods)


def _method_note(methods) -> str:
    """What a capability's ``needs`` adds for a trigger fired under some methods only."""
    return "" if set(methods) == set(LIGHTHOUSE_METHODS) else f", fired with {_fired_with(methods)}"


def capabilities(config: UsdConfig, build: str = FIRMWARE_RELEASE) -> list[Capability]:
    """Which of lhlink's analyses a recording with this config supports on firmware ``build``
    (a trigger fired under one ``lighthouse.method`` only says so in its ``needs``)."""
    logged = _logged(config, build)
    lh = LIGHTHOUSE_EVENTS[build]
    periodic = logged.get(FIXED_FREQUENCY, set())
    beam = lh.crossing_beam in logged and set(lh.crossing_beam_variables) <= logged[lh.crossing_beam]
    beam_needs = f"on:{lh.crossing_beam}" + (
        f" with {', '.join(lh.crossing_beam_variables)}" if lh.crossing_beam_variables else "") + \
        _method_note((CROSSING_BEAM,))
    sweeps = lh.sweep_angles in logged
    sweep_needs = f"on:{lh.sweep_angles}{_method_note(lh.sweep_methods)}"
    (replay_event, replay_variables), *_ = _replay_needs(build, CROSSING_BEAM)
    replay = replay_event in logged and set(replay_variables) <= logged[replay_event]
    replay_needs = sweep_needs if replay_event == lh.sweep_angles else (
        f"on:{replay_event} with {replay_variables[0]} ... {replay_variables[-1]} (the corrected "
        f"angles of stations 0 and 1){_method_note((CROSSING_BEAM,))}")
    others = [b for b in BUILDS if LIGHTHOUSE_EVENTS[b].frames is not None]
    frames_needs = f"on:{lh.frames}" if lh.frames is not None else \
        f"firmware {' or '.join(others)}: {build} has no trigger for the deck's frames"
    return [
        Capability("alignment with motion capture", "activeMarkerModeChanged" in logged,
                   "on:activeMarkerModeChanged (the LED clock-sync events)"),
        Capability("onboard crossing-beam accuracy and precision", beam, beam_needs),
        Capability("onboard EKF accuracy and precision", set(_STATE) <= periodic,
                   "stateEstimate.x/y/z in fixedFrequency"),
        Capability("crossing-beam replay from the logged angles", replay, replay_needs),
        Capability("EKF replay", sweeps and set(_IMU) <= periodic,
                   f"{sweep_needs} and gyro.x/y/z, acc.x/y/z in fixedFrequency"),
        Capability("raw FPGA frames", lh.frames is not None and lh.frames in logged, frames_needs),
    ]


def check(config: UsdConfig, build: str = FIRMWARE_RELEASE) -> list[usdconfig.Problem]:
    """What firmware ``build`` would skip or refuse (its triggers, 2026.08's log variables)."""
    return usdconfig.validate(config, known_events=set(BUILD_TRIGGERS[build]),
                              known_variables=set(log_variable_names()))


def notes(config: UsdConfig, build: str = FIRMWARE_RELEASE) -> list[usdconfig.Problem]:
    """What a researcher should know beside the problems: a skipped event another build logs
    (and what ``build`` logs instead), and a Lighthouse trigger fired under one method only."""
    found = []
    lh = LIGHTHOUSE_EVENTS[build]
    skipped = usdconfig.skipped(config, BUILD_TRIGGERS[build])
    for block in config.blocks:
        if block in skipped:
            for other in BUILDS:
                theirs = _roles(LIGHTHOUSE_EVENTS[other])
                role = next((r for r, event in theirs.items() if event == block.event), None)
                if other != build and role is not None:
                    ours = _roles(lh)[role]
                    instead = f"{build} logs them as {ours}" if ours else f"{build} does not log them"
                    found.append(usdconfig.Problem(block.line, f"{block.event} is the {other} "
                                                               f"build's {role}; {instead}"))
                    break
        elif block.event in (lh.sweep_angles, lh.crossing_beam):
            methods = lh.sweep_methods if block.event == lh.sweep_angles else (CROSSING_BEAM,)
            if set(methods) != set(LIGHTHOUSE_METHODS):
                found.append(usdconfig.Problem(block.line, f"{block.event} is fired only with "
                                                           f"{_fired_with(methods)}"))
    return found


def _roles(lh: LighthouseEvents) -> dict[str, str | None]:
    """A build's Lighthouse triggers by what they log."""
    return {"sweep angles": lh.sweep_angles, "crossing-beam estimates": lh.crossing_beam,
            "raw FPGA frames": lh.frames}
