"""The research issue's figures beside the firmware's own, on the dataset here.

A. LH2 crossing beam from the deck's raw frames: per LH2 crossing-beam folder,
   estimates per second (count over span) and the paper's frequency figure
   (mean ± std of 1/dt), jitter, and the mean aligned error of each moving
   file, for the onboard estimates (the baseline, what the Crazyflie logged)
   and the three pulse processors (and relaxed with the motion between the
   sweeps compensated). The processors' rules were developed on the
   shared subset's lh2_crossingBeam_jitter, _flight and _move files; on a full
   clone the other files are the held-out test.
B. The quality score against delta: per crossing-beam file with errors over
   5 cm, the ROC AUC of each feature and of the score, and the share of such
   errors left after rejecting the worst 10 % by delta and by the score. The
   score has no fitted parameter; its choice (the layout residual plus the
   motion's displacement, both mm) was made on the subset's
   lh2_crossingBeam_move/log00 and log01. Then what is
   left of those errors when the geometry is refined on the system's flights
   (not the hand-held files): how many of them are the geometry's, which no
   per-estimate score can see.
C. Geometry refined from motion capture: fitted on each system's hand-held
   crossing-beam folder (``*_crossingBeam_move``; LH1 has none in the shared
   subset, so its flight is fitted and judged on itself, said as such), the
   crossing-beam replay's mean aligned error on the flights with the recorded
   and the refined geometry, and beside them what a smooth position correction
   (a quadratic error field, fitted on the same files) reaches: the bound of
   what a better calibration can give. The EKF flights of the same room,
   replayed through the offline EKF with either geometry, are a second test
   held out from the fit.

Run: ``python3 bench/research.py [--write-results]`` (``LHLINK_DATASET`` as for the tests).
"""
from __future__ import annotations

import numpy as np

from _common import dataset_root, results

from lhlink.analysis.core import quality as quality_core
from lhlink.analysis.calibrate import refine_folders
from lhlink.analysis.core.alignment import rigid_transform
from lhlink.analysis.folders import analyze_file, analyze_folder
from lhlink.estimate import quality
from lhlink.estimate import registry
from lhlink.estimate.system import LighthouseSystem
from lhlink.protocol import recording, system_config, usdlog


def frames_report(folder) -> None:
    print(f"\n{folder.name}")
    print(f"  {'estimator':<30}{'per s':>7}{'1/dt [Hz]':>16}{'jitter [mm]':>13}  mean error per moving file [mm]")
    base = None
    from_frames = [e for e in registry.ESTIMATORS.values() if e.pulse_processor is not None]
    for estimator in (registry.ONBOARD, *from_frames):
        r = analyze_folder(folder, estimator)
        p = r.precision
        errors = [f"{f.accuracy.mean_m * 1000:.1f}" for f in r.files if f.accuracy is not None]
        ratio = "" if base is None else f"  ({p.per_s / base:.2f}x onboard)"
        base = base or p.per_s
        print(f"  {estimator.name:<30}{p.per_s:>7.1f}{p.freq_mean_hz:>8.2f} ± {p.freq_std_hz:<5.2f}"
              f"{p.jitter_mm:>13.3f}  {' '.join(errors) or '-'}{ratio}")


def quality_report(folder) -> None:
    system = LighthouseSystem.from_config(system_config.load(folder / recording.SYSTEM_CONFIG))
    for f in analyze_folder(folder).files:
        if f.alignment is None:
            continue
        feats = quality.onboard_features(usdlog.load(folder / f.name), system)
        used = f.alignment.index[f.alignment.valid]
        large = f.alignment.error_m > quality_core.LARGE_ERROR_M
        if feats is None or not large.any():
            continue
        aucs = {k: quality_core.auc(np.nan_to_num(v[used]), large) for k, v in feats.as_dict().items()}
        q = f.quality
        share = q["share_over_5cm"]
        cut = {k: 1 - share[f"reject10_{k}"] / share["all"] for k in ("delta", "score")}
        print(f"  {folder.name + '/' + f.name:<34} {int(large.sum()):>4} over 5 cm  "
              f"AUC score {q['auc_score']:.2f} delta {q['auc_delta']:.2f}; worst 10 % rejected: "
              f"score cuts {cut['score']:.0%}, delta {cut['delta']:.0%}")
        print("    features: " + ", ".join(f"{k} {v:.2f}" for k, v in aucs.items()))


def geometry_share_report(data) -> None:
    for system_name in ("lh1", "lh2"):
        flight, hand_held = (data / f"{system_name}_crossingBeam_{k}" for k in ("flight", "move"))
        if not (flight.is_dir() and hand_held.is_dir()):
            continue
        recorded = system_config.load(hand_held / recording.SYSTEM_CONFIG)
        refined = refine_folders([flight], recorded).config
        for path in recording.logs(hand_held):
            errors = [analyze_file(path, registry.CROSSING_BEAM_REPLAY,
                                   LighthouseSystem.from_config(c)).alignment.error_m
                      for c in (recorded, refined)]
            over = [float((e > quality_core.LARGE_ERROR_M).mean()) for e in errors]
            print(f"  {hand_held.name}/{path.name}: errors over 5 cm {over[0]:.1%} with the recorded "
                  f"geometry, {over[1]:.1%} with the geometry refined on {flight.name}")


def calibration_report(data) -> None:
    for system_name in ("lh1", "lh2"):
        flights = sorted((data / f"{system_name}_crossingBeam_flight").glob("log[0-9][0-9]"))
        hand_held = data / f"{system_name}_crossingBeam_move"
        fit_on = hand_held if hand_held.is_dir() else data / f"{system_name}_crossingBeam_flight"
        if not flights:
            continue
        recorded = system_config.load(fit_on / recording.SYSTEM_CONFIG)
        refinement = refine_folders([fit_on], recorded)
        held_out = "held out" if fit_on == hand_held else "IN SAMPLE: fitted on these flights"
        print(f"  {system_name.upper()}: fitted on {fit_on.name} ({refinement.samples} estimates; "
              f"station {refinement.station} moved {refinement.moved_mm:.1f} mm, turned "
              f"{refinement.turned_deg:.2f} deg; marker offset "
              f"{_offset(refinement.marker_offset_mm)}); flights {held_out}")
        system = LighthouseSystem.from_config(recorded)
        replayed = registry.CROSSING_BEAM_REPLAY
        correction = smooth_correction([_aligned(analyze_file(p, replayed, system))
                                        for p in recording.logs(fit_on)])
        for path in flights:
            as_recorded = analyze_file(path, replayed, system)
            refined = analyze_file(path, replayed, LighthouseSystem.from_config(refinement.config))
            errors = [as_recorded.accuracy.mean_m, refined.accuracy.mean_m]
            bound = corrected_error(_aligned(as_recorded), correction)
            print(f"    {path.parent.name}/{path.name}: mean error {errors[0] * 1000:.1f} mm recorded, "
                  f"{errors[1] * 1000:.1f} mm refined ({errors[1] / errors[0]:.2f}x); a smooth "
                  f"position correction fitted on the same files: {bound * 1000:.1f} mm (the bound)")
            if system_name == "lh2" and "lhUartFrame" in usdlog.load(path):
                compensated = registry.FRAMES_COMPENSATED
                errors = [analyze_file(path, compensated, s).accuracy.mean_m
                          for s in (system, LighthouseSystem.from_config(refinement.config))]
                print(f"      with the motion between the sweeps compensated ({compensated.name}): "
                      f"{errors[0] * 1000:.1f} mm recorded, {errors[1] * 1000:.1f} mm refined")
        ekf_flights = data / f"{system_name}_kalman_flight"
        for path in _same_room_logs(ekf_flights, recorded) if fit_on == hand_held else []:
            errors = [analyze_file(path, registry.EKF_REPLAY, s).accuracy.mean_m
                      for s in (system, LighthouseSystem.from_config(refinement.config))]
            print(f"    {path.parent.name}/{path.name} (offline EKF, held out): mean error "
                  f"{errors[0] * 1000:.1f} mm recorded, {errors[1] * 1000:.1f} mm refined "
                  f"({errors[1] / errors[0]:.2f}x)")


def _offset(mm) -> str:
    return "not told apart (a level deck)" if mm is None else "(" + ", ".join(f"{v:.1f}" for v in mm) + ") mm"


def _same_room_logs(folder, config) -> list:
    if not folder.is_dir() or system_config.load(folder / recording.SYSTEM_CONFIG) != config:
        return []
    return recording.logs(folder)


def _aligned(result) -> tuple[np.ndarray, np.ndarray]:
    """A file's valid replayed estimates and the motion capture, both in the Lighthouse frame."""
    a = result.alignment
    estimate = result.series.position[a.index[a.valid]].astype(np.float64)
    truth = (a.truth[a.valid] - a.translation) @ a.rotation  # mocap frame -> Lighthouse frame
    return estimate, truth


def _basis(p: np.ndarray) -> np.ndarray:
    """Quadratic in position: 10 terms per axis (a smooth room-fixed error field)."""
    x, y, z = p.T
    return np.stack([np.ones_like(x), x, y, z, x * x, y * y, z * z, x * y, x * z, y * z], axis=1)


def smooth_correction(pairs) -> np.ndarray:
    """Least-squares coefficients of the error (estimate minus truth) as a quadratic field."""
    estimate = np.concatenate([e for e, _ in pairs])
    error = estimate - np.concatenate([t for _, t in pairs])
    return np.linalg.lstsq(_basis(estimate), error, rcond=None)[0]


def corrected_error(pair, coefficients) -> float:
    """Mean error after the correction, the rigid alignment fitted again (it absorbs any offset)."""
    estimate, truth = pair
    corrected = estimate - _basis(estimate) @ coefficients
    r, t = rigid_transform(corrected, truth.T[:, None, :], np.ones((1, len(truth))))
    return float(np.linalg.norm(corrected @ r[0].T + t[0] - truth, axis=1).mean())


def main() -> None:
    data = dataset_root()
    folders = sorted(p for p in data.iterdir() if p.is_dir() and recording.logs(p))
    print("A. LH2 crossing beam from the raw frames (baseline: the onboard estimates)")
    for folder in folders:
        if folder.name.startswith("lh2_crossingBeam"):
            frames_report(folder)
    print("\nB. Quality score against delta (errors over 5 cm after alignment)")
    for folder in folders:
        if "crossingBeam" in folder.name and "jitter" not in folder.name:
            quality_report(folder)
    geometry_share_report(data)
    print("\nC. Geometry refined from motion capture (crossing-beam replay of the flights)")
    calibration_report(data)


if __name__ == "__main__":
    np.seterr(all="ignore")
    with results("research"):
        main()
