"""Every estimator and pulse processor lhlink runs, each named here once.

An :class:`Estimator` is what ``--estimator`` (``lhlink analyze``, ``lhlink replay``) and
``lhlink.analyze``/``lhlink.replay`` choose: the estimates the Crazyflie logged, or an offline
replay of one of its two Lighthouse methods (``lighthouse.method``, whose names the replays
take) from the logged sweep angles, or of the crossing beam from the deck's raw frames through
a pulse processor. A :class:`PulseProcessorSpec` is what ``lhlink mock --pulse-processor`` and a
scene's ``pulse_processor`` choose, and what a replay from frames runs; each knows the
Lighthouse system and the firmware build it applies to, so a build with other rules comes in
as entries of its own, looked up by name, system and build.

A name is resolved once, where it comes in (the command line, the Python API, a scene file);
the code inside is handed the entry and reads its fields, never its name.
"""
from __future__ import annotations

from dataclasses import dataclass

from lhlink.protocol.errors import excerpt
# DATASET_BUILD: the dataset's build, named in protocol.firmware; importable from here as well
from lhlink.protocol.firmware import CROSSING_BEAM, DATASET_BUILD, EKF, FIRMWARE_RELEASE

from ..errors import ChoiceError
from .constants import LH1, LH2, N_SENSORS


@dataclass(frozen=True)
class PulseProcessorSpec:
    """A pulse processor: the deck's FPGA frames into sweep angles, and on the dataset's build the
    crossing-beam trigger (:class:`lhlink.estimate.frames.PulseProcessor` for LH2, on 2026.08
    :class:`lhlink.estimate.pulse_v2.PulseProcessorV2`, whose core triggers estimates itself;
    :class:`lhlink.estimate.pulse_v1.PulseProcessorV1` for LH1 on both)."""

    name: str  # as --pulse-processor and a scene's pulse_processor spell it
    system_types: tuple[int, ...]  # the Lighthouse systems whose frames it reads
    build: str | None  # the firmware build whose frames and trigger it takes; None: any
    help: str
    frames: bool = True  # False: no FPGA frames, every sweep a sensor sees becomes an angle
    relaxed: bool = False  # the frames read less conservatively than the firmware does
    min_sensors: int = N_SENSORS  # a block of fewer sensors' frames is dropped

    @property
    def diagonals(self) -> bool:
        """Whether a position may come from one of the deck's diagonals (three sensors)."""
        return self.min_sensors < N_SENSORS

    def applies_to(self, system_type: int, build: str = DATASET_BUILD) -> bool:
        """Whether it reads the frames of ``system_type`` stations on firmware ``build``."""
        return system_type in self.system_types and self.build in (None, build)

    def for_system(self, system_type: int) -> "PulseProcessorSpec":
        """The processor of this name for ``system_type`` (the firmware's differs between LH1
        and LH2)."""
        return pulse_processor(self.name, system_type, self.build or DATASET_BUILD)


FIRMWARE = "firmware"
"""The name of the firmware's own pulse processor, whichever system and build."""

LH2_FIRMWARE = PulseProcessorSpec(
    FIRMWARE, (LH2,), DATASET_BUILD,
    "the dataset firmware's (pulse_processor_v2.c), with its crossing-beam trigger")
RELAXED = PulseProcessorSpec(
    "relaxed", (LH2,), DATASET_BUILD,
    "the same frames read less conservatively, with the same trigger", relaxed=True)
THREE_SENSOR = PulseProcessorSpec(
    "three-sensor", (LH2,), DATASET_BUILD,
    "relaxed, with three-sensor estimates too (one diagonal of the deck)", relaxed=True,
    min_sensors=N_SENSORS - 1)
LH1_FIRMWARE = PulseProcessorSpec(
    FIRMWARE, (LH1,), DATASET_BUILD,
    "the dataset firmware's LH1 one (pulse_processor_v1.c, lhlink.estimate.pulse_v1)")
LH2_FIRMWARE_2026 = PulseProcessorSpec(
    FIRMWARE, (LH2,), FIRMWARE_RELEASE,
    f"firmware {FIRMWARE_RELEASE}'s (pulse_processor_v2.c): up to 16 stations, estimates "
    "triggered by its core")
LH1_FIRMWARE_2026 = PulseProcessorSpec(
    FIRMWARE, (LH1,), FIRMWARE_RELEASE,
    f"firmware {FIRMWARE_RELEASE}'s LH1 one: pulse_processor_v1.c's rules as the dataset's "
    "build had them (lhlink.estimate.pulse_v1)")
IDEAL = PulseProcessorSpec(
    "ideal", (LH1, LH2), None, "no frames: every sweep a sensor sees becomes an angle",
    frames=False)

PULSE_PROCESSORS = (LH2_FIRMWARE, RELAXED, THREE_SENSOR, IDEAL, LH1_FIRMWARE, LH2_FIRMWARE_2026,
                    LH1_FIRMWARE_2026)
PULSE_PROCESSOR_NAMES = tuple(dict.fromkeys(p.name for p in PULSE_PROCESSORS))
"""What --pulse-processor and a scene's ``pulse_processor`` take."""


def pulse_processor(name: str, system_type: int, build: str = DATASET_BUILD) -> PulseProcessorSpec:
    """The pulse processor ``name`` stands for in a ``system_type`` room on firmware ``build``."""
    named = [p for p in PULSE_PROCESSORS if p.name == name]
    if not named:
        raise ChoiceError(f"pulse processor {excerpt(name)!r}: one of "
                          f"{', '.join(PULSE_PROCESSOR_NAMES)}")
    for p in named:
        if p.applies_to(system_type, build):
            return p
    if any(system_type in p.system_types for p in named):
        builds = sorted({p.build or "any" for p in named if system_type in p.system_types})
        raise ChoiceError(f"pulse processor {name!r}: none for firmware {build} (for "
                          f"{', '.join(builds)})")
    systems = sorted({s for p in named for s in p.system_types})
    raise ChoiceError(f"pulse processor {name!r}: {'/'.join(f'LH{s}' for s in systems)} only (an "
                      f"LH{system_type} deck runs the {FIRMWARE}'s)")


@dataclass(frozen=True)
class Estimator:
    """Where position estimates come from: the log, or a replay (its filter, its input)."""

    name: str  # as --estimator and the Python API's estimator spell it
    help: str
    kind: str | None  # CROSSING_BEAM or EKF: the filtering rule; None: whichever was logged
    onboard: bool = False  # the estimates the Crazyflie logged, no replay
    pulse_processor: PulseProcessorSpec | None = None  # a replay from the deck's raw frames
    compensate_motion: bool = False  # each moved back by the deck's motion between its sweeps


ONBOARD = Estimator("onboard", "the estimates the Crazyflie logged (the crossing beam's: "
                    f"lhCrossingBeam, or estPosition on firmware {FIRMWARE_RELEASE}; else the "
                    "EKF's stateEstimate)", None, onboard=True)
CROSSING_BEAM_REPLAY = Estimator(CROSSING_BEAM, "the crossing beam from the logged sweep angles "
                                 "(lhAngle), bit-faithful to the firmware's float32 pipeline",
                                 CROSSING_BEAM)
EKF_REPLAY = Estimator(EKF, "the Crazyflie's error-state Kalman filter over the log's IMU "
                       "samples and sweep angles", EKF)
FRAMES = Estimator("frames", "the LH2 crossing beam from the deck's raw frames (lhUartFrame) "
                   "through the dataset firmware's pulse processor", CROSSING_BEAM,
                   pulse_processor=LH2_FIRMWARE)
FRAMES_RELAXED = Estimator("frames-relaxed", "the same through a less conservative pulse "
                           "processor", CROSSING_BEAM, pulse_processor=RELAXED)
FRAMES_THREE_SENSOR = Estimator("frames-three-sensor", "the same through that one with "
                                "three-sensor estimates too (one diagonal of the deck)",
                                CROSSING_BEAM, pulse_processor=THREE_SENSOR)
FRAMES_COMPENSATED = Estimator("frames-compensated", "the less conservative one's, each estimate "
                               "moved back by the shift the deck's motion between its four sweeps "
                               "gave it (offline: it uses the next estimate)", CROSSING_BEAM,
                               pulse_processor=RELAXED, compensate_motion=True)

ESTIMATORS = {e.name: e for e in (ONBOARD, CROSSING_BEAM_REPLAY, EKF_REPLAY, FRAMES,
                                  FRAMES_RELAXED, FRAMES_THREE_SENSOR, FRAMES_COMPENSATED)}
"""Every estimator by name: ``lhlink analyze --estimator`` and ``lhlink.analyze`` take these."""
REPLAYS = {name: e for name, e in ESTIMATORS.items() if not e.onboard}
"""The offline replays: ``lhlink replay --estimator`` and ``lhlink.replay`` take these."""

RENAMED = {"replay-cb": CROSSING_BEAM_REPLAY, "replay-ekf": EKF_REPLAY, "replay-frames": FRAMES,
           "replay-frames-relaxed": FRAMES_RELAXED,
           "replay-frames-three-sensor": FRAMES_THREE_SENSOR,
           "replay-frames-compensated": FRAMES_COMPENSATED}
"""``lhlink analyze``'s former spellings, refused with the name that replaced them."""


class RenamedError(ChoiceError):
    """A former spelling of an estimator: ``new`` is the entry it names now."""

    def __init__(self, old: str, new: Estimator):
        super().__init__(f"estimator {old!r} is now {new.name!r}")
        self.old, self.new = old, new


def estimator(name: str | Estimator, among: dict = ESTIMATORS) -> Estimator:
    """The estimator ``name`` stands for among ``among`` (an entry stands for itself)."""
    found = name if isinstance(name, Estimator) else among.get(name)
    if found is not None and found in among.values():
        return found
    if name in RENAMED and RENAMED[name] in among.values():
        raise RenamedError(name, RENAMED[name])
    raise ChoiceError(f"estimator {excerpt(getattr(name, 'name', name))!r}: one of "
                      f"{', '.join(among)}")
