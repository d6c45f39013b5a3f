"""A scene: the stations, how the Crazyflie moves, its clock, and the motion-capture room.

Scenes are small YAML files (``lhlink/mock/scenes/`` ships ``default.yaml`` and the
four-station room ``four-stations.yaml``, each found by its name too: :func:`find`);
every key is optional; an unknown key, or a value of the wrong kind or out of
range, is refused, naming it. Paths are relative to the scene file.

```yaml
system_config: default-system-config.yaml   # the true stations
preload_geometry: true      # the Crazyflie starts knowing them (else: upload first)
motion: {kind: stationary, position: [0, 0, 0], yaw_deg: 0}   # or sweep, or flight (its motors)
noise: {angle_std_rad: 2.0e-5, occlusion_prob: 0.0}
clock_drift_ppm: 150        # Crazyflie clock against true time
mocap: {rate_hz: 300, latency_ms: 15, dropout_prob: 0.002, noise_std_m: 4.0e-5, clock_drift_ppm: -40,
        rotation_deg: [0, 0, 30], translation_m: [0.5, -0.2, 0.0]}
imu: {gyro_std_dps: 0.05, acc_std_g: 0.002}
battery_v: 4.1
seed: 1
decks: [active_marker, lighthouse, usd]   # top to bottom; any of the catalogue, [] for a bare one
max_n_bs: 4                 # the build's CONFIG_DECK_LIGHTHOUSE_MAX_N_BS (2-16): stations it keeps
firmware: "2026.08"         # the build it runs (or "2021", the dataset's): its card's triggers,
                            # its Lighthouse path, the version it reports
```

``max_n_bs`` is the Kconfig setting a Crazyflie's firmware was built with: its Lighthouse
memory holds that many stations (reads and writes past them fail), its pulse processor drops
the channels past them (pulse_processor_v2.c ``handleAngles``), its persist request and storage
stop there (crtp_localization_service.c, lighthouse_storage.c) and ``lighthouse.bsAvailable``
holds that many bits. A station of the room past it still sweeps the deck, unused.
"""
from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lhlink.protocol import safe_yaml, system_config
from lhlink.protocol.errors import excerpt
from lhlink.protocol.lighthouse_mem import DEFAULT_STATIONS, MAX_STATIONS, MIN_STATIONS, Geometry
from lhlink.protocol.firmware import BUILDS, DATASET_BUILD, FIRMWARE_RELEASE
from lhlink.protocol.mocap import Mocap
from lhlink.protocol.system_config import SystemConfig

from ..errors import LhlinkError
from ..estimate import registry
from ..estimate.constants import LH1, LH2
from ..estimate.registry import LH2_FIRMWARE, PulseProcessorSpec
from .decks import CATALOG, PAPER_DECKS
from .decks.lighthouse import Noise
from .motion import FlownBody, Stationary, Sweep

SCENES = Path(__file__).resolve().parent / "scenes"
DEFAULT_SCENE = SCENES / "default.yaml"


class SceneError(LhlinkError):
    pass


@dataclass
class MocapSettings:
    rate_hz: float = 300.0
    latency_ms: float = 15.0
    dropout_prob: float = 0.002
    noise_std_m: float = 4e-5  # per axis, of the marker centroid
    clock_drift_ppm: float = -40.0
    rotation_deg: tuple = (0.0, 0.0, 30.0)  # xyz Euler angles, Lighthouse -> mocap frame
    translation_m: tuple = (0.5, -0.2, 0.0)

    @property
    def rotation(self) -> np.ndarray:
        return Rotation.from_euler("xyz", self.rotation_deg, degrees=True).as_matrix()


@dataclass
class Scene:
    system: SystemConfig
    motion: object
    preload_geometry: bool = True
    noise: Noise = field(default_factory=Noise)
    clock_drift_ppm: float = 150.0
    mocap: MocapSettings = field(default_factory=MocapSettings)
    gyro_std_dps: float = 0.05
    acc_std_g: float = 0.002
    battery_v: float = 4.1
    seed: int = 1
    decks: tuple = PAPER_DECKS  # top to bottom: the paper's three unless the scene says otherwise
    motion_spec: dict = field(default_factory=dict)  # the scene file's motion (what rebuilds it)
    # simulate the FPGA's frames and run this processor on them (registry.IDEAL: ideal sweeps)
    pulse_processor: PulseProcessorSpec = LH2_FIRMWARE
    card_stalls: bool = True  # the uSD card stalls as the dataset's did (decks.usd.CardStalls)
    max_n_bs: int = DEFAULT_STATIONS  # the build's CONFIG_DECK_LIGHTHOUSE_MAX_N_BS
    firmware: str = FIRMWARE_RELEASE  # the build it runs (protocol.firmware.BUILDS)

    def deck_model(self) -> str:
        """One line saying how the Lighthouse deck is simulated (processor and noise): a rate,
        precision or accuracy measured on the mock is only as real as these."""
        system = self.system.system_type
        name = {LH1: "LH1", LH2: "LH2"}.get(system, f"system {system}")
        if self.pulse_processor.frames and system == LH2:
            deck = (f"{name} deck at the FPGA's frames, through the '{self.pulse_processor.name}' "
                    "pulse processor")
        elif self.pulse_processor.frames and system == LH1:
            deck = f"{name} deck at the FPGA's frames, through the firmware's LH1 pulse processor"
        else:
            deck = f"{name} deck with ideal sweeps (every sweep a sensor sees becomes an angle)"
        noise = self.noise
        if noise == Noise.measured(system):
            told = f"the measured {name} sweep noise, {noise.angle_std_rad:.2g} rad (Noise.measured)"
        else:
            told = f"the scene's sweep noise, {noise.angle_std_rad:.2g} rad"
        if noise.occlusion_prob:
            told += f", {noise.occlusion_prob:.2g} of sweeps missed"
        if noise.sync_loss_prob and system == LH1:
            told += f", {noise.sync_loss_prob:.2g} of a station's sweeps lost to every sensor"
        card = "; the uSD card stalls as the dataset's did" if self.card_stalls else ""
        return f"firmware {self.firmware}: {deck}; {told}{card}"

    def moved(self, offset, seed: int) -> "Scene":
        """The same scene with its own body (started ``offset`` metres away) and random seed: one
        Crazyflie of a swarm in the room."""
        offset = np.asarray(offset, float)
        spec = dict(self.motion_spec)
        key = {"stationary": "position", "sweep": "center"}.get(spec.get("kind", "stationary"), "start")
        default = [0.0, 0.0, 1.0] if key == "center" else [0.0, 0.0, 0.0]
        spec[key] = (np.asarray(spec.get(key, default), float) + offset).tolist()
        return replace(self, motion=_motion(spec), motion_spec=spec, seed=seed)


def looking_at(origin, target, roll_rad: float = 0.0) -> Geometry:
    """A station at ``origin`` aimed at ``target`` (its rotor's x axis), mounted level but for
    ``roll_rad`` about that axis: the geometry of a station placed in a room by hand."""
    origin, target = np.asarray(origin, float), np.asarray(target, float)
    forward = (target - origin) / np.linalg.norm(target - origin)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    return Geometry(origin, np.column_stack([forward, c * left + s * up, -s * left + c * up]), True)


def standing(system: SystemConfig, position, yaw_deg: float = 0.0,
             pulse_processor: PulseProcessorSpec = LH2_FIRMWARE, seed: int = 1) -> Scene:
    """A Crazyflie standing still at ``position``, turned ``yaw_deg``, in the room ``system``
    (the measured sweep noise of that system, the packaged scene's IMU and motion capture): a
    stationary recording re-staged, as
    :func:`lhlink.estimate.pose.stationary_pose` finds it in a real log, on the dataset's
    firmware build. The pulse processor is the one of ``pulse_processor``'s name for the
    room's system."""
    base = load(DEFAULT_SCENE)
    spec = {"kind": "stationary", "position": [float(v) for v in position], "yaw_deg": float(yaw_deg)}
    return replace(base, system=system, motion=_motion(spec), motion_spec=spec, seed=seed,
                   noise=Noise.measured(system.system_type), firmware=DATASET_BUILD,
                   pulse_processor=pulse_processor.for_system(system.system_type))


def hand_held(system: SystemConfig, center, amplitude, seed: int = 1) -> Scene:
    """A Crazyflie swept by hand (level, a Lissajous figure of ``amplitude`` about ``center``)
    in the room ``system``, with that system's measured sweep noise: a hand-held recording
    re-staged."""
    scene = standing(system, center, 0.0, seed=seed)
    spec = {"kind": "sweep", "center": [float(v) for v in center],
            "amplitude": [float(v) for v in amplitude]}
    return replace(scene, motion=_motion(spec), motion_spec=spec)


def _card_stalls(value) -> bool:
    if value not in ("measured", "none"):
        raise ValueError(f"card_stalls {excerpt(repr(value))}: measured (as the dataset's cards) "
                         "or none")
    return value == "measured"


def _max_n_bs(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or \
            not MIN_STATIONS <= value <= MAX_STATIONS:
        raise ValueError(f"max_n_bs {excerpt(repr(value))}: the firmware's "
                         f"CONFIG_DECK_LIGHTHOUSE_MAX_N_BS, a whole number {MIN_STATIONS} to "
                         f"{MAX_STATIONS}")
    return value


def firmware(value) -> str:
    """A build by name (a scene's ``firmware``, ``--firmware``); YAML reads an unquoted
    ``2026.08`` or ``2021`` as a number, taken as written."""
    name = value if isinstance(value, str) else repr(value) \
        if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    if name not in BUILDS:
        raise ValueError(f"firmware {excerpt(repr(value))}: one of {', '.join(BUILDS)}")
    return name


SETTINGS = ("like", "system_config", "preload_geometry", "motion", "noise", "clock_drift_ppm",
            "mocap", "imu", "battery_v", "seed", "decks", "pulse_processor", "card_stalls",
            "max_n_bs", "firmware")
MOCAP_SETTINGS = tuple(f.name for f in fields(MocapSettings))
DRIFT = (lambda v: abs(v) < 1e5, "parts per million, between -100000 and 100000")
SPREAD = (lambda v: 0 <= v < 1e3, "a standard deviation, 0 or more (below 1000)")
PROBABILITY = (lambda v: 0 <= v <= 1, "a probability, 0 to 1")
PLACE = (lambda v: abs(v) < 1e3, "metres, between -1000 and 1000")
ANGLE = (lambda v: True, "an angle, a finite number")
MOTION = {"stationary": ("position", "yaw_deg"), "sweep": ("center", "amplitude", "period_s"),
          "flight": ("start", "yaw_rad")}


def packaged() -> list[str]:
    """The names of the packaged scenes (their files in :data:`SCENES`, without ``.yaml``)."""
    return sorted(p.stem for p in SCENES.glob("*.yaml") if not p.stem.endswith("system-config"))


def find(name: str | Path) -> Path:
    """A scene file by its path, or a packaged scene by its name (``four-stations``, with or
    without ``.yaml``); a file of that name here comes first. SceneError names what is neither."""
    path = Path(name)
    if path.exists():
        return path
    stem = path.name[:-len(".yaml")] if path.name.endswith(".yaml") else path.name
    if path.parent == Path(".") and stem in packaged():
        return SCENES / f"{stem}.yaml"
    raise SceneError(f"{excerpt(str(name))}: no such scene file, nor a packaged scene (one of "
                     f"{', '.join(packaged())})")


def load_settings(path: Path) -> dict:
    """A scene file's mapping of settings, as written (one line naming the file when it is not)."""
    data = safe_yaml.load(path, SceneError) or {}
    if not isinstance(data, dict):
        raise SceneError(f"{path}: a scene is a mapping of settings")
    return data


def load(path: str | Path = DEFAULT_SCENE, over: dict | None = None) -> Scene:
    """A scene file. ``like: OTHER.yaml`` starts from that scene's settings; ``noise: measured``
    (or no noise line) is the sweep noise measured for the room's system. A value of the wrong
    kind or out of range raises SceneError naming the file and the key. ``path`` may name a
    packaged scene (:func:`find`); ``over`` holds settings over the file's, checked as if
    written in it (``{"pulse_processor": "ideal"}``)."""
    path = find(path)
    data = load_settings(path)
    try:
        if "like" in data:  # another scene's settings (a file beside this one), these over them
            data = {**load_settings(path.parent / _text(data, "like", "")), **data}
        data = {**data, **(over or {})}
        _known(data, SETTINGS)
        system = system_config.load(path.parent / _text(data, "system_config",
                                                         "default-system-config.yaml"))
        motion = _section(data, "motion")
        imu = _section(data, "imu", ("gyro_std_dps", "acc_std_g"))
        return Scene(system=system, motion=_motion(motion), motion_spec=dict(motion),
                     preload_geometry=_flag(data, "preload_geometry", True),
                     noise=_noise(data, system.system_type),
                     clock_drift_ppm=_number(data, "clock_drift_ppm", 150.0, *DRIFT),
                     mocap=_mocap(_section(data, "mocap", MOCAP_SETTINGS)),
                     gyro_std_dps=_number(imu, "gyro_std_dps", 0.05, *SPREAD, "imu."),
                     acc_std_g=_number(imu, "acc_std_g", 0.002, *SPREAD, "imu."),
                     battery_v=_number(data, "battery_v", 4.1, lambda v: 0 < v < 10,
                                       "volts, above 0 and below 10"),
                     seed=_seed(data.get("seed", 1)),
                     decks=checked_decks(_names(data, "decks", list(PAPER_DECKS))),
                     pulse_processor=registry.pulse_processor(
                         _text(data, "pulse_processor", registry.FIRMWARE), system.system_type),
                     card_stalls=_card_stalls(data.get("card_stalls", "measured")),
                     max_n_bs=_max_n_bs(data.get("max_n_bs", DEFAULT_STATIONS)),
                     firmware=firmware(data.get("firmware", FIRMWARE_RELEASE)))
    except (TypeError, ValueError, KeyError) as e:
        raise SceneError(f"{path}: {e}") from None


def _known(section: dict, names, where: str = "") -> None:
    unknown = [k for k in section if k not in names]
    if unknown:
        raise ValueError(f"{where}{excerpt(unknown[0])}: not a setting here (one of "
                         f"{', '.join(names)})")


def _section(data: dict, key: str, names=None) -> dict:
    value = data.get(key)
    value = {} if value is None else value  # "imu:" with nothing after it
    if not isinstance(value, dict):
        raise ValueError(f"{key} {excerpt(repr(value))}: a mapping of settings (name: value)")
    if names is not None:
        _known(value, names, f"{key}.")
    return value


def _number(section: dict, key: str, default, ok, what: str, where: str = "") -> float:
    value = section.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or not ok(value):
        raise ValueError(f"{where}{key} {excerpt(repr(value))}: {what}")
    return float(value)


def _vector(section: dict, key: str, default, ok, what: str, where: str = "") -> tuple:
    value = section.get(key, default)
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"{where}{key} {excerpt(repr(value))}: three numbers, {what}")
    return tuple(_number({key: v}, key, None, ok, what, where) for v in value)


def _flag(section: dict, key: str, default: bool) -> bool:
    value = section.get(key, default)
    if not isinstance(value, bool):
        raise ValueError(f"{key} {excerpt(repr(value))}: true or false")
    return value


def _text(section: dict, key: str, default: str) -> str:
    value = section.get(key, default)
    if not isinstance(value, str):
        raise ValueError(f"{key} {excerpt(repr(value))}: a name")
    return value


def _names(section: dict, key: str, default: list) -> list:
    value = section.get(key, default)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{key} {excerpt(repr(value))}: a list of names")
    return value


def _seed(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2 ** 64:
        raise ValueError(f"seed {excerpt(repr(value))}: a whole number, 0 or more (below 2**64)")
    return value


def _noise(data: dict, system_type: int) -> Noise:
    if data.get("noise", "measured") == "measured":
        return Noise.measured(system_type)
    noise = _section(data, "noise", ("angle_std_rad", "occlusion_prob", "sync_loss_prob"))
    return Noise(_number(noise, "angle_std_rad", 0.0, lambda v: 0 <= v < 1,
                         "radians, 0 or more (below 1)", "noise."),
                 _number(noise, "occlusion_prob", 0.0, *PROBABILITY, "noise."),
                 _number(noise, "sync_loss_prob", 0.0, *PROBABILITY, "noise."))


def _mocap(section: dict) -> MocapSettings:
    d, at = MocapSettings(), "mocap."
    return MocapSettings(
        rate_hz=_number(section, "rate_hz", d.rate_hz, lambda v: 0 < v <= 10_000,
                        "frames per second, above 0 (at most 10000)", at),
        latency_ms=_number(section, "latency_ms", d.latency_ms, lambda v: 0 <= v < 10_000,
                           "milliseconds, 0 or more (below 10000)", at),
        dropout_prob=_number(section, "dropout_prob", d.dropout_prob, *PROBABILITY, at),
        noise_std_m=_number(section, "noise_std_m", d.noise_std_m, *SPREAD, at),
        clock_drift_ppm=_number(section, "clock_drift_ppm", d.clock_drift_ppm, *DRIFT, at),
        rotation_deg=_vector(section, "rotation_deg", d.rotation_deg, *ANGLE, at),
        translation_m=_vector(section, "translation_m", d.translation_m, *PLACE, at))


def checked_decks(names) -> tuple:
    """Deck names checked against the catalogue. Without the Lighthouse deck no sweeps arrive;
    without the uSD deck nothing logs; the firmware's parameters for them stay, reading 0."""
    unknown = [n for n in names if n not in CATALOG]
    if unknown:
        raise ValueError(f"unknown deck {excerpt(unknown[0])!r} (one of {', '.join(CATALOG)})")
    return tuple(names)


def _motion(spec: dict):
    """The body a scene's ``motion`` describes (its values checked: ValueError names the key)."""
    kind = spec.get("kind", "stationary")
    if not isinstance(kind, str) or kind not in MOTION:
        raise ValueError(f"motion.kind {excerpt(repr(kind))}: stationary, sweep or flight")
    _known(spec, ("kind",) + MOTION[kind], "motion.")
    at = "motion."
    if kind == "stationary":
        return Stationary(_vector(spec, "position", [0.0, 0.0, 0.0], *PLACE, at),
                          _number(spec, "yaw_deg", 0.0, *ANGLE, at))
    if kind == "sweep":
        return Sweep(_vector(spec, "center", [0.0, 0.0, 1.0], *PLACE, at),
                     _vector(spec, "amplitude", [0.8, 0.8, 0.4], lambda v: 0 <= v < 1e3,
                             "metres, 0 or more (below 1000)", at),
                     _vector(spec, "period_s", (6.0, 8.5, 4.0), lambda v: 0 < v < 1e6,
                             "seconds, above 0", at))
    return FlownBody(list(_vector(spec, "start", [0.0, 0.0, 0.0], *PLACE, at)),
                     _number(spec, "yaw_rad", 0.0, *ANGLE, at))


STILL_BATCH = 8  # frames of a still body computed at once, from this many on


class MocapRecorder:
    """The motion-capture room: 300 Hz frames of the marker centroid while the LEDs are lit.

    Its own clock (offset and drift), its own frame (a rigid transform from the
    Lighthouse frame), a latency (each frame shows the truth that long ago) and
    dropouts (NaN rows, as when not all four markers are seen).
    """

    def __init__(self, settings: MocapSettings, rng: np.random.Generator):
        self.s = settings
        self.rng = rng
        self.rows = array("d")  # per frame its time (ms) and position: 32 bytes, 300 a second
        self.lit = False
        self._next = np.inf
        self.clock_offset_ms = 7.0e6
        self._rotation = settings.rotation  # the room's frame, fixed: computed once
        self._translation = np.asarray(settings.translation_m, float)
        self._seen = None  # the last true position, and where the room's frame puts it

    def leds(self, on: bool, t_s: float) -> None:
        if on and not self.lit:
            self.rows = array("d")
            self._next = t_s
        self.lit = on
        if not on:
            self._next = np.inf

    def next_time(self) -> float:
        return self._next

    def fire(self, t_s: float, pose) -> None:
        self._next = t_s + 1 / self.s.rate_hz  # first: a frame that fails is lost, not retried
        truth = pose(t_s - self.s.latency_ms / 1000)
        key = truth.tobytes()
        if self._seen is None or key != self._seen[0]:  # a body at rest: computed once
            self._seen = (key, self._rotation @ truth + self._translation)
        p = self._seen[1]
        p = p + self.rng.normal(0, self.s.noise_std_m, 3) if self.s.noise_std_m else p
        if self.rng.random() < self.s.dropout_prob:
            p = np.full(3, np.nan)
        t_ms = self.clock_offset_ms + t_s * 1000 * (1 + self.s.clock_drift_ppm * 1e-6)
        self.rows.append(t_ms)
        self.rows.extend(p)

    def fire_still(self, t_end: float, pose) -> None:
        """The frames due up to ``t_end`` of a body standing still throughout: at once (a few,
        where numpy's cost per call would be more than theirs, one by one)."""
        period = 1 / self.s.rate_hz
        n = int((t_end - self._next) // period) + 1
        if n < STILL_BATCH:
            while self._next <= t_end:
                self.fire(self._next, pose)
            return
        t_s = self._next + period * np.arange(n)
        self._next = float(t_s[-1]) + period
        truth = pose(float(t_s[0]) - self.s.latency_ms / 1000)
        key = truth.tobytes()
        if self._seen is None or key != self._seen[0]:
            self._seen = (key, self._rotation @ truth + self._translation)
        p = np.repeat(self._seen[1][None], n, axis=0)
        if self.s.noise_std_m:
            p = p + self.rng.normal(0, self.s.noise_std_m, (n, 3))
        p[self.rng.random(n) < self.s.dropout_prob] = np.nan
        t_ms = self.clock_offset_ms + t_s * 1000 * (1 + self.s.clock_drift_ppm * 1e-6)
        self.rows.frombytes(np.column_stack([t_ms, p]).tobytes())

    def recording(self) -> Mocap | None:
        rows = np.frombuffer(self.rows, np.float64).reshape(-1, 4)
        if len(rows) < 2:
            return None
        return Mocap(rows[:, 0].copy(), rows[:, 1:].copy())
