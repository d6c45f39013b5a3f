"""The whole shared dataset analysed by lhlink vs the published brute-force alignment.

The baseline is the paper's method as published: for every pair of start/end
offsets on the 5 ms grid (-100..95 ms), a full alignment (rescale, three
np.interp calls, Arun's SVD fit, mean error), one pair at a time. lhlink
searches coarse to fine with batched numpy evaluations and refines to
0.25 ms. Both run here on the same files (best of a few runs each): the moving tracks, the
ones lhlink aligns (a stationary track pins no rotation down, so lhlink
reports its precision only). Target: at least 10x.
"""
import numpy as np

from _common import best_time, dataset_root, results

from lhlink.analysis.core.alignment import AlignmentInput, sync_events
from lhlink.analysis.folders import analyze_folder
from lhlink.protocol import recording
from lhlink.analysis.core.metrics import is_stationary, precision
from lhlink.estimate.series import CROSSING_BEAM, onboard
from lhlink.protocol import mocap, usdlog


def published_mean_error(p: AlignmentInput, off_start: float, off_end: float) -> float:
    t, pos = p.series.t_ms, p.series.position
    start, end = p.start_ms + off_start, p.end_ms + off_end
    scale = p.mocap_duration_ms / (end - start)
    after = np.argwhere(t >= start)
    first = after[0][0] if len(after) else 0
    after = np.argwhere(t >= end)
    last = after[0][0] if len(after) else -1
    t_s = ((t - start) / 1000 * scale)[first:last]
    est = pos[first:last]
    truth = np.stack([np.interp(t_s, p.mocap_t_s, p.mocap.position[:, k]) for k in range(3)], 1)
    valid = ~np.isnan(truth).any(axis=1)
    if p.series.kind == CROSSING_BEAM:
        valid &= p.series.delta[first:last] < 0.1
    else:
        ta = (p.series.angle_t_ms - start) / 1000 * scale
        for g in np.flatnonzero(np.diff(ta) > 0.25):
            valid &= ~((t_s >= ta[g]) & (t_s <= ta[g + 1] + 1.0))
    a, b = est[valid], truth[valid]
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1, 1, d]) @ u.T
    return float(np.linalg.norm(a @ r.T + (cb - r @ ca) - b, axis=1).mean())


def published(p: AlignmentInput):
    best = (np.inf, None)
    for s in np.arange(-100, 100, 5):
        for e in np.arange(-100, 100, 5):
            err = published_mean_error(p, s, e)
            if err < best[0]:
                best = (err, (s, e))
    return best


def published_run(folders) -> dict:
    """The whole dataset the published way: same decoding and precision, brute-force alignment."""
    best = {}
    for folder in folders:
        times, positions = [], []
        for path in recording.logs(folder):
            log = usdlog.load(path)
            track = mocap.load(path.with_name(f"mocap{path.name[3:]}.npy"))
            series = onboard(log)
            times.append(series.t_ms)
            positions.append(series.position)
            if not is_stationary(track.position):
                best[f"{folder.name}/{path.name}"] = published(
                    AlignmentInput(series, track, *sync_events(log)))
        precision(times, positions)
    return best


def main() -> None:
    folders = sorted(p for p in dataset_root().iterdir() if p.is_dir())
    base = published_run(folders)
    t_base = best_time(lambda: published_run(folders), repeat=2)
    # what the published method computes (lhlink analyze without --json): no quality report
    analysed = [analyze_folder(folder, report_quality=False) for folder in folders]
    t_ours = best_time(lambda: [analyze_folder(folder, report_quality=False) for folder in folders],
                       repeat=3)
    t_json = best_time(lambda: [analyze_folder(folder) for folder in folders], repeat=3)
    ours = {f"{r.name}/{f.name}": f.alignment for r in analysed for f in r.files if f.alignment}
    worse = [n for n in base if ours[n].mean_error_m > base[n][0] + 1e-12]
    print(f"{len(folders)} folders, {sum(len(r.files) for r in analysed)} logs, "
          f"{len(ours)} moving logs aligned")
    print(f"published method (5 ms brute force)   {t_base:7.2f} s")
    print(f"lhlink analyze                        {t_ours:7.2f} s   ({t_base / t_ours:.1f}x, target 10x)")
    print(f"lhlink analyze --json (quality report) {t_json:6.2f} s   ({t_base / t_json:.1f}x)")
    print(f"files where lhlink's optimum is worse than the grid's: {len(worse)} {worse}")


if __name__ == "__main__":
    with results("analyze"):
        main()
