"""``lhlink analyze --export-tum``: each analysed log's tracks as TUM files for evo, raw and
aligned, each with a header comment that says what it holds.

Per log ``FOLDER_LOG_*.tum``, on two clocks: the Crazyflie's (``estimate_raw``) and the motion
capture's own (every other file; its seconds as the file records them):

- ``estimate_raw``: every estimate as the estimator gave it: the Crazyflie's clock (s), the
  Lighthouse frame, the attitude where it is known (:mod:`lhlink.estimate.attitude`);
- ``groundtruth_raw``: the motion capture as recorded: its clock, its frame, the frames
  without a fix left out;
- ``estimate_raw_mocap_clock``: the valid points of lhlink's alignment (those its accuracy
  figures are computed from) as the estimator gave them (Lighthouse frame, attitude), at
  the times lhlink's time alignment puts them on the motion capture's clock: the spatial
  alignment is left to evo (``--align``). The Crazyflie's clock runs about 1 % off the motion
  capture's, so ``estimate_raw`` and ``groundtruth_raw`` cannot be associated by time;
- ``estimate`` and ``groundtruth``: the same points aligned by lhlink: the estimates (and
  their attitude) moved into the motion capture's frame by the fitted rotation and
  translation, and the motion capture interpolated at their times.

``evo_ape tum X_groundtruth.tum X_estimate_raw_mocap_clock.tum --align`` (evo finds the
transform), and ``evo_ape tum X_groundtruth.tum X_estimate.tum`` (lhlink's), report lhlink's
mean, median, RMS and max: the same points at the same times. Against ``groundtruth_raw``
evo takes the motion-capture frame nearest in time (up to half a frame away) unless told
``--sync_method interpolation``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from lhlink.protocol import recording, system_config, tum, usdlog
from lhlink.protocol.errors import FormatError

from ..estimate.attitude import Attitude, attitude
from ..estimate.registry import ONBOARD, Estimator
from ..estimate.system import LighthouseSystem
from .folders import FileResult, FolderResult

COLUMNS = "timestamp tx ty tz qx qy qz qw (s, m; quaternion body to frame, scalar last)"


@dataclass
class TumFile:
    name: str  # file name
    text: str


def _finite(t_s: np.ndarray, position: np.ndarray, q: np.ndarray | None):
    keep = np.isfinite(position).all(axis=1) & np.isfinite(t_s)
    return keep, tum.Trajectory(t_s[keep], position[keep], None if q is None else q[keep])


def clock_map(file: FileResult) -> tuple[float, float]:
    """``(a, b)``: lhlink's alignment puts a Crazyflie time ``t`` (s) at ``a + b t`` on the
    motion capture's own clock (s), from the times it gave the aligned estimates."""
    a = file.alignment
    t_cf = file.series.t_ms[a.index] / 1000
    b, a0 = np.polyfit(t_cf - t_cf[0], a.t_s, 1)
    return float(file.mocap.t_ms[0] / 1000 + a0 - b * t_cf[0]), float(b)


def files_of(folder: FolderResult, file: FileResult, estimator: Estimator, att: Attitude) -> list[TumFile]:
    """The TUM files of one analysed log (``att``: its estimates' attitude)."""
    stem, where = f"{folder.name}_{file.name}", f"{folder.name}/{file.name}"
    s, a = file.series, file.alignment
    q = att.quaternion_xyzw
    out = []
    keep, raw = _finite(s.t_ms / 1000, s.position, q)
    header = [f"lhlink analyze --export-tum: {where}, the {estimator.name} estimates ({s.kind}) as given",
              f"columns: {COLUMNS}",
              "clock: the Crazyflie's (s since it started); frame: the Lighthouse system's",
              f"attitude: {att.source}"]
    if not keep.all():
        header.append(f"{int((~keep).sum())} estimates without a position left out")
    if a is not None:
        offset, scale = clock_map(file)
        header.append(f"lhlink's alignment puts a time t of this clock at {offset:.6f} + "
                      f"{scale:.9f} t on the motion capture's (LED sync events, offsets "
                      f"{a.offsets_ms[0]:+.2f} / {a.offsets_ms[1]:+.2f} ms): a drift that a "
                      "constant time offset (evo's --t_offset) does not take out; "
                      f"{stem}_estimate_raw_mocap_clock.tum has it applied")
    out.append(TumFile(f"{stem}_estimate_raw.tum", tum.dumps(raw, header)))
    if file.mocap is not None:
        m = file.mocap
        keep, track = _finite(m.t_ms / 1000, m.position, None)
        header = [f"lhlink analyze --export-tum: {where}, the motion capture as recorded",
                  f"columns: {COLUMNS}",
                  "clock: the motion capture's (s); frame: the motion capture's",
                  "attitude: identity: the file holds the markers' centroid only",
                  f"{int((~keep).sum())} frames without a fix left out"]
        out.append(TumFile(f"{stem}_groundtruth_raw.tum", tum.dumps(track, header)))
    if a is None:
        return out
    v = a.valid
    used = a.index[v]
    t = file.mocap.t_ms[0] / 1000 + a.t_s[v]
    moved = None
    if q is not None:
        moved = (Rotation.from_matrix(a.rotation) * Rotation.from_quat(q[used])).as_quat()
    acc = a.accuracy
    clock = (f"clock: the motion capture's (s), as groundtruth_raw's; the estimates' times put on "
             f"it by lhlink's time alignment (LED sync events, offsets {a.offsets_ms[0]:+.2f} / "
             f"{a.offsets_ms[1]:+.2f} ms, the clocks' rates told apart), the motion capture's "
             f"first frame at {file.mocap.t_ms[0] / 1000:.6f} s")
    points = (f"the {acc.n} valid points lhlink's accuracy is computed from: mean "
              f"{acc.mean_m:.6f} m, RMS {acc.rms_m:.6f}, median {acc.median_m:.6f}, max "
              f"{acc.max_m:.6f}")
    out.append(TumFile(f"{stem}_estimate_raw_mocap_clock.tum", tum.dumps(
        tum.Trajectory(t, s.position[used], None if q is None else q[used]),
        [f"lhlink analyze --export-tum: {where}, the {estimator.name} estimates ({s.kind}) as "
         "given, on the motion capture's clock: the spatial alignment is left to evo",
         f"columns: {COLUMNS}", clock,
         "frame: the Lighthouse system's, as estimated (evo_ape tum "
         f"{stem}_groundtruth.tum {stem}_estimate_raw_mocap_clock.tum --align fits the "
         "transform and reports lhlink's figures)", points, f"attitude: {att.source}"])))
    common = [f"columns: {COLUMNS}", clock,
              "frame: the motion capture's; the estimates moved by rotation "
              f"{np.round(a.rotation, 9).tolist()} and translation "
              f"{np.round(a.translation, 9).tolist()} m", points]
    out.append(TumFile(f"{stem}_estimate.tum", tum.dumps(
        tum.Trajectory(t, a.estimate[v], moved),
        [f"lhlink analyze --export-tum: {where}, the {estimator.name} estimates ({s.kind}) aligned",
         *common, f"attitude: {att.source}"])))
    out.append(TumFile(f"{stem}_groundtruth.tum", tum.dumps(
        tum.Trajectory(t, a.truth[v]),
        [f"lhlink analyze --export-tum: {where}, the motion capture at the aligned estimates' "
         "times (linear interpolation)", *common,
         "attitude: identity: the file holds the markers' centroid only"])))
    return out


def _system(folder: FolderResult) -> LighthouseSystem | None:
    path = folder.path / recording.SYSTEM_CONFIG
    try:
        return LighthouseSystem.from_config(system_config.load(path)) if path.exists() else None
    except FormatError:
        return None  # the analysis named it already; the attitude says it has none


def tum_files(results: list[FolderResult], estimator: Estimator = ONBOARD) -> list[TumFile]:
    """Every analysed log's TUM files. Reads each log again for its attitude (the crossing
    beam's needs its sweep angles and the folder's stations)."""
    out = []
    for r in results:
        system = _system(r) if r.files else None
        for f in r.files:
            log = usdlog.load(r.path / f.name)
            out += files_of(r, f, estimator, attitude(f.series, estimator, log, system))
    return out
