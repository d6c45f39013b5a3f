"""A room's base-station geometry estimated with cflib's own solver: cfclient's wizard, step by step.

The procedure of cfclient's geometry wizard (``geo_estimator_widget.py``), through
cflib's classes (``cflib.localization``):

1. origin, 2. x axis (1 m along +x: ``LhGeoEstimationManager.REFERENCE_DIST``),
3. xy plane (one or more places on the floor): each an average of the
   ``LH_ANGLE_STREAM`` angles (``LighthouseSweepAngleAverageReader``, 50 sweeps of a
   station), kept when at least two stations were seen;
4. the space: single samples of the matched stream (``LighthouseMatchedSweepAngleReader``,
   the stations seen within 25 ms), the Crazyflie held still at each place.

``LhGeoEstimationManager.estimate_geometry`` then runs ``LighthouseInitialEstimator``,
``LighthouseGeometrySolver``, ``LighthouseSystemAligner`` and ``LighthouseSystemScaler``
on them, as the wizard's solver thread does. The samples can be saved and solved again later
in the wizard's own session format (cfclient auto-saves ``lh_geo_*.yaml`` files in it).

Who moves the Crazyflie: a person, asked at each step (``prompt``), or a mock's hand
(:class:`lhlink.device.hand.HandClient`, or ``MockServer`` itself in-process), which puts it
at :data:`ORIGIN`, :data:`X_AXIS`, :data:`XY_PLANE` and the space's points.
"""
from __future__ import annotations

import io
import math
import threading
from dataclasses import dataclass, field

import numpy as np
from cflib.localization import (LhDeck4SensorPositions, LighthouseSweepAngleAverageReader,
                                LighthouseSweepAngleReader)
from cflib.localization.lighthouse_cf_pose_sample import LhCfPoseSample, LhCfPoseSampleType
from cflib.localization.lighthouse_geo_estimation_manager import (LhGeoEstimationManager,
                                                                  LhGeoInputContainer)
from cflib.localization.lighthouse_sweep_angle_reader import LighthouseMatchedSweepAngleReader

from lhlink.protocol import output, safe_yaml
from lhlink.protocol.lighthouse_mem import Geometry
from lhlink.protocol.system_config import SystemConfig

from ..errors import LhlinkError
from . import base_stations
from .link import Device

ORIGIN = (0.0, 0.0, 0.0)
X_AXIS = (LhGeoEstimationManager.REFERENCE_DIST, 0.0, 0.0)
XY_PLANE = ((0.0, 1.0, 0.0), (1.0, 1.0, 0.0), (-0.6, 0.7, 0.0))
SPACE_BOX = ((-0.8, 0.8), (-0.8, 0.8), (0.3, 1.5))  # metres around the origin, for a hand
SPACE_SAMPLES = 16
SETTLE_S = 0.15
"""After a hand moves the Crazyflie, this much simulated time before measuring: the sweeps
then in the deck's pipeline were taken where it was before."""
AVERAGE_TIMEOUT_S = 10.0  # cfclient gives an average 2 s; a busy machine's mock needs longer
MATCHED_TIMEOUT_S = 5.0  # cfclient: 1 s
MIN_STATIONS = 2  # a sample seen by fewer tells the solver nothing
STEPS = ("origin", "x axis", "xy plane", "space")
INSTRUCTIONS = {
    "origin": "put the Crazyflie on the floor where the origin shall be, level, its front "
              "towards +x",
    "x axis": "put it on the floor 1 m from the origin along +x, level, its front towards +x",
    "xy plane": "put it on the floor elsewhere in the flight space, off the x axis",
    "space": "hold it still somewhere in the flight space, seen by two stations or more",
}


class EstimateError(LhlinkError):
    """The geometry could not be estimated: too few stations seen, the solver failed, or a
    recording of samples that cannot be read."""


@dataclass
class Measured:
    """One step's measurement: the stations seen, sweeps averaged per station, kept or not."""

    step: str
    stations: list[int]
    sweeps: dict[int, int] = field(default_factory=dict)  # averaged steps only
    kept: bool = False

    def line(self) -> str:
        if not self.stations:
            return f"{self.step}: no station seen; not kept"
        seen = ", ".join(str(s) for s in self.stations)
        counts = f" ({', '.join(str(self.sweeps[s]) for s in self.stations)} sweeps averaged)" \
            if self.sweeps else ""
        verdict = "kept" if self.kept else f"not kept (fewer than {MIN_STATIONS} stations)"
        return f"{self.step}: stations {seen} seen{counts}; {verdict}"


@dataclass
class Residuals:
    """The solved geometry against its own samples: the solver's residual (a sensor's distance
    from the plane each measured angle gives, as ``LighthouseGeometrySolver`` defines it) and
    cflib's crossing-beam error per sample (``LhGeoEstimationManager``'s ``error_stats``)."""

    rms_m: float
    max_m: float
    n: int  # angles compared
    crossing_mean_m: float
    crossing_max_m: float

    def line(self) -> str:
        return (f"residuals: rms {self.rms_m * 1000:.2f} mm, max {self.max_m * 1000:.2f} mm over "
                f"{self.n} angles; crossing-beam error per sample mean "
                f"{self.crossing_mean_m * 1000:.2f} mm, max {self.crossing_max_m * 1000:.2f} mm")


@dataclass
class Estimate:
    """The estimated stations (``geometries``: station -> Geometry in the frame the origin, x
    axis and xy plane samples define), how it went, and cflib's solution object."""

    geometries: dict[int, Geometry]
    measured: list[Measured]
    residuals: Residuals
    converged: bool
    solution: object
    container: LhGeoInputContainer

    @property
    def samples_kept(self) -> int:
        return sum(m.kept for m in self.measured)

    def config(self, calibrated: SystemConfig) -> SystemConfig:
        """A system-config with these geometries and ``calibrated``'s system type and
        calibrations (what the Crazyflie decoded from the stations' light)."""
        return SystemConfig(calibrated.system_type, dict(self.geometries),
                            {sid: c for sid, c in calibrated.calibrations.items()
                             if sid in self.geometries})

    def save_samples(self, path, force: bool = False) -> None:
        """The samples in cfclient's session format (``LhGeoInputContainer``'s YAML)."""
        text = io.StringIO()
        self.container.save_as_yaml_file(text)
        output.write(path, text.getvalue(), force)


def space_points(n: int = SPACE_SAMPLES, seed: int = 26) -> list[tuple]:
    """``n`` places in :data:`SPACE_BOX` with a yaw each (degrees), the same for a seed: where
    a hand holds the Crazyflie for the space's samples."""
    rng = np.random.default_rng(seed)
    low, high = np.array(SPACE_BOX).T
    points = rng.uniform(low, high, (n, 3))
    yaws = rng.uniform(-45.0, 45.0, n)
    return [(tuple(float(v) for v in p), float(yaw)) for p, yaw in zip(points, yaws)]


class _Wait:
    """A cflib callback turned into a value waited for, with a timeout."""

    def __init__(self):
        self.done, self.value = threading.Event(), None

    def __call__(self, value=None) -> None:
        self.value = value
        self.done.set()


def _averaged(device: Device, step: str, timeout_s: float) -> tuple[Measured, LhCfPoseSample]:
    """cfclient's ``TimeoutAngleReader``: the angles of each station seen, averaged."""
    got = _Wait()
    reader = LighthouseSweepAngleAverageReader(device.cf, got)
    reader.start_angle_collection()
    try:
        if not got.done.wait(timeout_s):
            device.check_link()
    finally:
        reader.stop_angle_collection()
    recorded = got.value or {}
    stations = sorted(recorded)
    measured = Measured(step, stations, {s: recorded[s][0] for s in stations},
                        len(stations) >= MIN_STATIONS)
    return measured, LhCfPoseSample({s: recorded[s][1] for s in stations})


def _matched(device: Device, timeout_s: float) -> tuple[Measured, LhCfPoseSample | None]:
    """One sample of the matched stream (the wizard's space step)."""
    got, timed_out = _Wait(), threading.Event()
    reader = LighthouseMatchedSweepAngleReader(device.cf, got, timeout_cb=timed_out.set,
                                               sample_count=1, min_bs=MIN_STATIONS)
    reader.start(timeout=timeout_s)
    try:
        while not got.done.wait(0.05):
            if timed_out.is_set():
                device.check_link()
                return Measured("space", []), None
    finally:
        reader.stop()
    sample = got.value
    stations = sorted(sample.angles_calibrated)
    return Measured("space", stations, kept=len(stations) >= MIN_STATIONS), sample


def collect(device: Device, hand=None, prompt=None, space: int = SPACE_SAMPLES,
            xy_plane=XY_PLANE, say=lambda line: None, settle_s: float = SETTLE_S,
            average_timeout_s: float = AVERAGE_TIMEOUT_S,
            matched_timeout_s: float = MATCHED_TIMEOUT_S) -> tuple[LhGeoInputContainer, list[Measured]]:
    """The wizard's samples. With ``hand`` (``place(position, yaw_deg)`` and ``wait(seconds)``:
    a mock's) it puts the Crazyflie at each place itself; else ``prompt(step, instruction)``
    is asked before each measurement and returns False when the person is done with the step
    (or gives up on the origin or x axis). ``say`` hears one line per measurement. Firmware
    without the matched stream (2021) gets the space's samples averaged as the others."""
    if hand is None and prompt is None:
        raise EstimateError("nobody to move the Crazyflie: give a hand (a mock's) or a prompt")
    container = LhGeoInputContainer(LhDeck4SensorPositions.positions)
    measured: list[Measured] = []
    matched = device.has_param(LighthouseMatchedSweepAngleReader.MATCHED_STREAM_PARAM)

    def places(step: str, where):
        """Once per measurement: after the hand has put it there, or the person says so."""
        if hand is not None:
            for position, yaw_deg in where:
                hand.place(position, yaw_deg)
                hand.wait(settle_s)
                yield
        else:
            while prompt(step, INSTRUCTIONS[step]):
                yield

    def measure(step: str) -> LhCfPoseSample | None:
        nonlocal matched
        if step == "space" and matched:
            result, sample = _matched(device, matched_timeout_s)
            if not result.stations and not any(m.step == "space" and m.stations for m in measured):
                # the parameter there but no matched stream at all (the mock's 2021 build keeps
                # 2026.08's parameter table): the space averaged, as on firmware without it
                matched = False
                result, sample = _averaged(device, step, average_timeout_s)
        else:
            result, sample = _averaged(device, step, average_timeout_s)
        measured.append(result)
        say(result.line())
        return sample if result.kept else None

    for step, place, store in (("origin", ORIGIN, container.set_origin_sample),
                               ("x axis", X_AXIS, container.set_x_axis_sample)):
        for _ in places(step, [(place, 0.0)]):
            sample = measure(step)
            if sample is not None:
                store(sample)
                break
        else:
            last = measured[-1].line() if measured and measured[-1].step == step else \
                f"{step}: not measured"
            raise EstimateError(f"{last}; the stations must see the Crazyflie there")
    for _ in places("xy plane", [(p, 0.0) for p in xy_plane]):
        sample = measure("xy plane")
        if sample is not None:
            container.append_xy_plane_sample(sample)
    for _ in places("space", space_points(space)):
        sample = measure("space")
        if sample is not None:
            container.append_xyz_space_samples([sample])
    return container, measured


def load_samples(path) -> LhGeoInputContainer:
    """Samples recorded in cfclient's session format (``lh_geo_*.yaml``, or ``save_samples``)."""
    text = safe_yaml.read_text(path, EstimateError)
    container = LhGeoInputContainer(LhDeck4SensorPositions.positions)
    try:
        container.populate_from_file_yaml(io.StringIO(text))
    except Exception as e:  # noqa: BLE001 - cflib's reader raises what YAML and its classes raise
        first = str(e).strip().splitlines()[0][:80] if str(e).strip() else type(e).__name__
        raise EstimateError(f"{path}: not a cfclient geometry session file ({first})") from None
    return container


def solve(container: LhGeoInputContainer, measured: list[Measured] | None = None) -> Estimate:
    """cflib's estimation on the samples; EstimateError saying which step's samples fail."""
    data = container.get_data_copy()
    solution = LhGeoEstimationManager.estimate_geometry(data)
    if not solution.progress_is_ok or not solution.bs_poses:
        problems = [f"{what}: {info}" for ok, what, info in (
            (solution.is_origin_sample_valid, "origin", solution.origin_sample_info),
            (solution.is_x_axis_samples_valid, "x axis", solution.x_axis_samples_info),
            (solution.is_xy_plane_samples_valid, "xy plane", solution.xy_plane_samples_info))
            if not ok] + ([solution.general_failure_info] if solution.general_failure_info else [])
        raise EstimateError("cflib's geometry estimation failed at '"
                            f"{solution.progress_info}'" + (f" ({'; '.join(problems)})"
                                                            if problems else ""))
    geometries = {int(sid): Geometry(np.asarray(pose.translation, float),
                                     np.asarray(pose.rot_matrix, float), True)
                  for sid, pose in sorted(solution.bs_poses.items())}
    stats = solution.error_stats
    return Estimate(geometries, measured or [], _residuals(solution, float(stats.mean),
                                                          float(stats.max)),
                    bool(solution.has_converged), solution, container)


def _residuals(solution, crossing_mean: float, crossing_max: float) -> Residuals:
    """``LighthouseGeometrySolver``'s residual at the solution: for every sensor and angle of
    the samples the solver used, tan(predicted - measured) times the station's distance."""
    sensors = LhDeck4SensorPositions.positions
    values = []
    for sample in solution.samples:
        if sample.sample_type == LhCfPoseSampleType.VERIFICATION or not sample.is_valid \
                or not sample.has_pose:
            continue
        pose = sample.pose
        for sid, vectors in sample.angles_calibrated.items():
            station = solution.bs_poses.get(sid)
            if station is None:
                continue
            distance = float(np.linalg.norm(station.translation - pose.translation))
            for k, vector in enumerate(vectors):
                local = station.inv_rotate_translate(pose.rotate_translate(sensors[k]))
                predicted = (math.atan2(local[1], local[0]), math.atan2(local[2], local[0]))
                measured = (vector.lh_v1_horiz_angle, vector.lh_v1_vert_angle)
                values += [math.tan(p - m) * distance for p, m in zip(predicted, measured)]
    v = np.abs(np.asarray(values, float))
    return Residuals(float(np.sqrt(np.mean(v ** 2))) if v.size else math.nan,
                     float(v.max()) if v.size else math.nan, int(v.size), crossing_mean,
                     crossing_max)


def estimate(device: Device, hand=None, prompt=None, space: int = SPACE_SAMPLES,
             say=lambda line: None, **timing) -> tuple[Estimate, SystemConfig]:
    """The whole procedure on a connected Crazyflie: samples (:func:`collect`), cflib's solution
    (:func:`solve`), and the system-config to write: the estimated geometries with the system
    type and calibrations the Crazyflie holds (decoded from the stations' light)."""
    device.require(params=[LighthouseSweepAngleReader.ANGLE_STREAM_PARAM])
    container, measured = collect(device, hand, prompt, space, say=say, **timing)
    result = solve(container, measured)
    calibrated = base_stations.read(device)
    missing = sorted(set(result.geometries) - set(calibrated.calibrations))
    if missing:
        raise EstimateError(f"{device.uri}: no calibration for stations {missing}; the Crazyflie "
                            "has not decoded it from their light")
    return result, result.config(calibrated)
