"""The whole shared dataset analysed by lhlink vs the published brute-force alignment.

The baseline is the paper's method as published: for every pair of start/end
offsets on the 5 ms grid (-100..95 ms), a full alignment (rescale, three
np.interp calls, Arun's SVD fit, mean error), one pair at a time, in one process.
lhlink is timed as ``lhlink analyze --json`` runs it: the quality score of every moving
crossing-beam file included, the files spread over the cores (``--jobs``, default all of
them), and also one process alone and without the quality score. Both run here on the
same files in the same run (best of a few runs each). Target: at least 15x on two cores.

Each run is timed by the clock on the wall and by the CPU time it took (lhlink's processes
included). On a machine that other work keeps busy the wall clock says little, so the
figure for two idle cores is also reckoned from CPU times alone: what one process spends
beside its files (the folders' plans and figures), plus the files' own CPU times shared out
over the processes as ``analyze`` hands them out (largest file first, each to the first
process free, the calling process one of them).
"""
import os
import resource
import time

import numpy as np

from _common import dataset_root, results

from lhlink.analysis import folders as analysis
from lhlink.analysis.core.alignment import AlignmentInput, sync_events
from lhlink.analysis.core.metrics import is_stationary, precision
from lhlink.estimate.series import CROSSING_BEAM, onboard
from lhlink.protocol import mocap, recording, usdlog

TARGET = 15.0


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
            track = mocap.load(recording.mocap_for(path))
            series = onboard(log)
            times.append(series.t_ms)
            positions.append(series.position)
            if not is_stationary(track.position):
                best[f"{folder.name}/{path.name}"] = published(
                    AlignmentInput(series, track, *sync_events(log)))
        precision(times, positions)
    return best


def _cpu_s() -> float:
    """CPU time of this process and of its children that have ended (the pool's processes)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def timed(fn, repeat: int) -> tuple[float, float, object]:
    """Fastest wall time and fastest CPU time of ``repeat`` runs, and the last run's result."""
    walls, cpus = [], []
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), _cpu_s()
        out = fn()
        walls.append(time.perf_counter() - wall)
        cpus.append(_cpu_s() - cpu)
    return min(walls), min(cpus), out


def file_cpu_s(folders) -> dict:
    """Each log's CPU time analysed alone (quality score included), by path."""
    plans = [analysis._plan(folder, analysis.ONBOARD) for folder in folders]
    out = {}
    for _, system, logs in plans:
        for path in logs:
            cpu = time.process_time()
            analysis._outcome(path, analysis.ONBOARD, system, None, True)
            out[path] = time.process_time() - cpu
    return out


def two_idle_cores_s(per_file: dict, processes: int) -> float:
    """How long the files' CPU times take over ``processes`` processes handed out as the pool
    does (largest file first, each to the first process free)."""
    free = [0.0] * processes
    for path in sorted(per_file, key=lambda p: -p.stat().st_size):
        k = int(np.argmin(free))
        free[k] += per_file[path]
    return max(free)


def main() -> None:
    folders = sorted(p for p in dataset_root().iterdir() if p.is_dir())
    jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    analysis.analyze_folders(folders[:1])  # the first call's imports and caches off the clock
    w_base, c_base, base = timed(lambda: published_run(folders), repeat=2)
    w_plain, c_plain, _ = timed(lambda: analysis.analyze_folders(folders, report_quality=False),
                                repeat=3)
    w_one, c_one, analysed = timed(lambda: analysis.analyze_folders(folders), repeat=3)
    w_all, c_all, parallel = timed(lambda: analysis.analyze_folders(folders, jobs=jobs), repeat=3)
    same = analysis.to_json(parallel) == analysis.to_json(analysed)
    per_file = file_cpu_s(folders)
    serial = max(0.0, c_one - sum(per_file.values()))  # the folders' plans and figures
    idle = serial + two_idle_cores_s(per_file, jobs)
    ours = {f"{r.name}/{f.name}": f.alignment for r in analysed for f in r.files if f.alignment}
    worse = [n for n in base if ours[n].mean_error_m > base[n][0] + 1e-12]
    print(f"{len(folders)} folders, {sum(len(r.files) for r in analysed)} logs, "
          f"{len(ours)} moving logs aligned; {jobs} cores")
    print(f"{'':44}{'wall [s]':>9}{'CPU [s]':>9}   published / lhlink")
    print(f"{'published method (5 ms brute force)':44}{w_base:9.2f}{c_base:9.2f}")
    for name, w, c in ((f"lhlink analyze --json, {jobs} processes", w_all, c_all),
                       ("lhlink analyze --json, 1 process", w_one, c_one),
                       ("lhlink analyze (no quality score), 1 process", w_plain, c_plain)):
        print(f"{name:44}{w:9.2f}{c:9.2f}   {w_base / w:5.1f}x wall, {c_base / c:5.1f}x CPU")
    print(f"lhlink analyze --json on {jobs} idle cores, from CPU times: {idle:.2f} s "
          f"({c_base / idle:.1f}x the published CPU time, target {TARGET:g}x on two cores)")
    print(f"  the share no file has {serial:.2f} s; the largest file {max(per_file.values()):.2f} s "
          f"({max(per_file, key=per_file.get).parent.name})")
    print(f"{jobs} processes give what one does: {'yes' if same else 'NO'}")
    print(f"files where lhlink's optimum is worse than the grid's: {len(worse)} {worse}")


if __name__ == "__main__":
    with results("analyze"):
        main()
