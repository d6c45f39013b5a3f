"""What a uSD ``config.txt`` lets lhlink compute from the recordings it makes, and the paper's set-up.

The firmware skips what it does not know; a recording made with a config
that lacks the LED sync event or the raw angles cannot be aligned or
replayed afterwards, and nothing says so until then. :func:`check` says so
before the recording.
"""
from __future__ import annotations

from dataclasses import dataclass

from lhlink.protocol import usdconfig
from lhlink.protocol.events import FIRMWARE_2021_ONLY, FIXED_FREQUENCY
from lhlink.protocol.firmware import CROSSING_BEAM, EKF, FIRMWARE_RELEASE, log_variable_names
from lhlink.protocol.usdconfig import EventBlock, UsdConfig

_STATE = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z"]
_IMU = ["gyro.x", "gyro.y", "gyro.z", "acc.x", "acc.y", "acc.z"]


def paper_setup(method: str = CROSSING_BEAM) -> UsdConfig:
    """The dataset's recording configuration (its ``config.txt``; for ``"ekf"`` the Lighthouse
    part of ``config_kalman.txt``): 100 Hz state, delta and IMU, the LED sync event, the raw
    angles and FPGA frames, and for the crossing beam its onboard estimates."""
    blocks = [EventBlock(FIXED_FREQUENCY, ["lighthouse.delta", *_STATE, *_IMU], 100, 1),
              EventBlock("activeMarkerModeChanged"), EventBlock("lhAngle")]
    if method == CROSSING_BEAM:
        blocks.append(EventBlock("lhCrossingBeam"))
    elif method != EKF:
        raise ValueError(f"method is {CROSSING_BEAM!r} or {EKF!r}, not {method!r}")
    blocks.append(EventBlock("lhUartFrame"))
    return UsdConfig(buffer_size=2048, file_stem="log", enable_on_startup=False, blocks=blocks)


@dataclass(frozen=True)
class Capability:
    name: str
    possible: bool
    needs: str  # what it takes from the config


def capabilities(config: UsdConfig) -> list[Capability]:
    """Which of lhlink's analyses a recording with this config supports."""
    events = {b.event for b in config.blocks}
    ff = config.block(FIXED_FREQUENCY)
    periodic = set(ff.variables) if ff and ff.mode else set()
    return [
        Capability("alignment with motion capture", "activeMarkerModeChanged" in events,
                   "on:activeMarkerModeChanged (the LED clock-sync events)"),
        Capability("onboard crossing-beam accuracy and precision", "lhCrossingBeam" in events,
                   "on:lhCrossingBeam"),
        Capability("onboard EKF accuracy and precision", set(_STATE) <= periodic,
                   "stateEstimate.x/y/z in fixedFrequency"),
        Capability("crossing-beam replay from raw angles", "lhAngle" in events,
                   "on:lhAngle (the 2021 firmware's raw and corrected sweep angles)"),
        Capability("EKF replay", "lhAngle" in events and set(_IMU) <= periodic,
                   "on:lhAngle and gyro.x/y/z, acc.x/y/z in fixedFrequency"),
        Capability("raw FPGA frames", "lhUartFrame" in events, "on:lhUartFrame"),
    ]


def check(config: UsdConfig) -> list[usdconfig.Problem]:
    """What the firmware would skip or refuse, with the current firmware's log variables known."""
    return usdconfig.validate(config, known_variables=set(log_variable_names()))


def notes(config: UsdConfig) -> list[usdconfig.Problem]:
    """Events only the dataset's 2021 firmware logs: a Crazyflie on the current release skips them."""
    return [usdconfig.Problem(b.line, f"{b.event} is logged by the dataset's 2021 firmware; "
                                      f"{FIRMWARE_RELEASE} skips it (its raw angles are estSweepAngle)")
            for b in config.blocks if b.event in FIRMWARE_2021_ONLY]
