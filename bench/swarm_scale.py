"""How big a mock swarm this machine keeps in real time, and what one Crazyflie costs.

Two parts:

- CPU per Crazyflie per simulated second, idle (no client, the card not logging: after a few
  seconds standing it rests), grounded (standing, with a 10 Hz log block of the estimate and
  the attitude, as a cflib client logging it makes one) and flying (a high-level take-off,
  then go-tos round a square, the same log block), for this checkout and for a
  ``--before`` one (by default a temporary ``git worktree`` of ``main``), both measured in
  this run, alternately, the least of ``--repeat`` runs each. The simulation is stepped
  directly, in the service loop's slices (``bench/mock_digest.py``'s driver): CPU time of
  simulated time, whatever else the machine runs. Beside them, what ``lhlink mock`` itself
  costs idle, served on the wall clock (its process's CPU over wall seconds), and an idle
  served swarm of ten over the cores (CPU per member per simulated second, and its clock's
  share of the wall clock).
- The largest swarm that keeps real time, grounded and flying: ``lhlink mock --swarm N
  --processes K`` (K: the machine's cores, at most N) as a user runs it, each member with a
  cflib client connected and logging at 10 Hz, for each size of ``--sizes`` until one falls
  behind. Kept means: over the measured window every member's log data came at 10 Hz and its
  Crazyflie clock moved on with the wall clock (at least 97 % of it, the lag grown by under
  0.25 s), and the mock said nothing about falling behind. Measured only on a quiet machine:
  with a 1-minute load average above ``--max-load`` it is skipped (``--force`` runs it anyway;
  its figures then say what the other load left over).

The frame-level deck (the scene's pulse processor, the firmware's by default) and the packaged
two-station scene unless ``--scene`` names another.

    python bench/swarm_scale.py [--scene SCENE] [--before REF|PATH] [--cpu-only]
"""
from __future__ import annotations

import argparse
import importlib.abc
import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from _common import WRITE_FLAG, results

ROOT = Path(__file__).resolve().parent.parent
BENCH = Path(__file__).resolve().parent
CPU_SIM_S = 4.0  # simulated seconds measured, each part
IDLE_SETTLE_S = 5.0  # simulated seconds before an idle one is measured (it rests after 3)
SETTLE_S, SERVED_S = IDLE_SETTLE_S, 8.0  # a served mock: wall seconds before and while it is measured
SIZES = (1, 2, 3, 4, 6, 8, 10, 12, 14, 16)
WINDOW_S = 12.0  # wall seconds measured per swarm, once its clients log (and fly)
KEEPS_RATE = 0.97  # the Crazyflie clock's share of the wall clock that counts as real time
LAG_GROWTH_S = 0.25  # as Health.BEHIND_S: more lag than this grown over the window is behind
LOG_HZ = 10
LOG_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stabilizer.roll",
            "stabilizer.pitch", "stabilizer.yaw")
SQUARE = ((0.3, 0.0), (0.3, 0.3), (0.0, 0.3), (0.0, 0.0))  # go-to offsets, metres
HOVER_M = 0.5
PARTS = {"idle": "idle, stepped", "grounded": "grounded, logging, stepped",
         "flying": "flying, logging, stepped", "served": "idle, served (per wall s)",
         "swarm_served": "idle, a served swarm of 10 (per member per simulated s)",
         "swarm_pace": "  its simulated s per wall s"}
IDLE_SWARM = 10


# --- CPU per simulated second -------------------------------------------------------------

class _ProtocolOf(importlib.abc.MetaPathFinder):
    """``lhlink.protocol`` from another checkout's ``protocol/`` (this environment's install maps
    it to this one's)."""

    def __init__(self, root: Path):
        self.base = root / "protocol"

    def find_spec(self, name, path=None, target=None):
        if name != "lhlink.protocol" and not name.startswith("lhlink.protocol."):
            return None
        where = self.base.joinpath(*name.split(".")[2:])
        if where.is_dir():
            return importlib.util.spec_from_file_location(
                name, where / "__init__.py", submodule_search_locations=[str(where)])
        return importlib.util.spec_from_file_location(name, where.with_suffix(".py"))


def cpu_costs(scene_path: str | None) -> dict:
    """CPU s per simulated s of one Crazyflie, idle and flying, with the lhlink imported."""
    sys.path.insert(0, str(BENCH))
    import mock_digest as drive
    from lhlink.mock.crazyflie import SimCrazyflie
    from lhlink.mock.scene import DEFAULT_SCENE, load
    from lhlink.protocol.crtp import HighLevel

    def crazyflie() -> SimCrazyflie:
        card = Path(tempfile.mkdtemp(prefix="lhlink-scale-")) / "card"
        return SimCrazyflie(load(scene_path or DEFAULT_SCENE), card)

    def measure(cf, each=None) -> float:
        start, end = time.process_time(), cf.t + CPU_SIM_S
        while cf.t < end - 1e-9:
            if each:
                each()
            drive.run(cf, min(0.5, end - cf.t), [])
        return (time.process_time() - start) / CPU_SIM_S

    idle = crazyflie()
    idle.watched = False  # no client (a checkout from before resting ignores it)
    drive.run(idle, IDLE_SETTLE_S, [])
    result = {"idle": measure(idle)}
    grounded = crazyflie()
    drive.log_block(grounded, period_10ms=100 // LOG_HZ)
    drive.run(grounded, 1.0, [])
    result["grounded"] = measure(grounded)
    flying = crazyflie()
    drive.log_block(flying, period_10ms=100 // LOG_HZ)
    drive.high_level(flying, "<BBff?f", HighLevel.TAKEOFF_2, 0, HOVER_M, 0.0, False, 1.5)
    drive.run(flying, 2.0, [])
    corners = iter(SQUARE * 100)

    def next_corner():
        x, y = next(corners)
        drive.high_level(flying, "<BBBBfffff", HighLevel.GO_TO_2, 0, 1, 0, x - 0.15, y - 0.15,
                         0.0, 0.0, 0.5)
    result["flying"] = measure(flying, next_corner)
    result["flying_z_m"] = float(flying.body.state.position[2])
    return result


def _use_checkout(root: str) -> None:
    root_path = Path(root)
    sys.path.insert(0, str(root_path))
    sys.meta_path.insert(0, _ProtocolOf(root_path))


def _cpu_child(root: str, scene: str | None) -> None:
    _use_checkout(root)  # (a swarm's processes are spawned with this path)
    print(json.dumps({**cpu_costs(scene), **idle_swarm(scene)}))


def _serve_child(root: str, scene: str | None) -> None:
    """``lhlink mock`` of the checkout at ``root``, on a free port, until interrupted."""
    _use_checkout(root)
    from lhlink.cli.main import main as lhlink
    sys.exit(lhlink(["mock", "--port", "0"] + (["--scene", scene] if scene else [])))


def idle_swarm(scene_path: str | None) -> dict:
    """A served swarm of :data:`IDLE_SWARM` no client talks to, over the cores: CPU s per member
    per simulated s, and its simulated clock's share of the wall clock (a swarm that cannot keep
    up shows it there, not in its CPU)."""
    from lhlink.mock.scene import DEFAULT_SCENE, load
    from lhlink.mock.swarm import Swarm
    n = IDLE_SWARM
    with Swarm(n, load(scene_path or DEFAULT_SCENE), port=0,
               processes=min(os.cpu_count() or 1, n)) as swarm:
        time.sleep(SETTLE_S)
        start, cpu0, sim0 = time.monotonic(), _tree_cpu_s(os.getpid()), min(swarm.sim_times())
        time.sleep(SERVED_S)
        sim = min(swarm.sim_times()) - sim0
        wall, cpu = time.monotonic() - start, _tree_cpu_s(os.getpid()) - cpu0
    return {"swarm_served": cpu / max(sim, 1e-9) / n, "swarm_pace": sim / wall}


def _cpu_of(root: Path, scene: str | None) -> dict:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--cpu-child", str(root)]
                         + (["--scene", scene] if scene else []),
                         capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        sys.exit(f"swarm_scale: measuring {root} failed:\n{out.stderr[-2000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["served"] = _served_cpu(root, scene)
    return result


def _served_cpu(root: Path, scene: str | None) -> float:
    """CPU s per wall s of a served mock no client talks to (after it has settled)."""
    mock = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve-child",
                             str(root)] + (["--scene", scene] if scene else []),
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        mock.stdout.readline()  # serving
        time.sleep(SETTLE_S)
        start, cpu0 = time.monotonic(), _tree_cpu_s(mock.pid)
        time.sleep(SERVED_S)
        return (_tree_cpu_s(mock.pid) - cpu0) / (time.monotonic() - start)
    finally:
        mock.send_signal(2)
        try:
            mock.wait(timeout=30)
        except subprocess.TimeoutExpired:
            mock.kill()
            mock.wait()


@contextmanager
def checkout_of(before: str):
    """A folder holding ``before``: a checkout's path as it is, or a git ref checked out in a
    temporary worktree (removed afterwards)."""
    if Path(before).is_dir():
        yield Path(before).resolve()
        return
    tmp = Path(tempfile.mkdtemp(prefix="lhlink-before-")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tmp), before],
                   check=True)
    try:
        yield tmp
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp)],
                       check=False)


def cpu_part(before: str, scene: str | None, repeat: int) -> dict:
    runs: dict = {"before": [], "after": []}
    with checkout_of(before) as old:
        for _ in range(repeat):  # alternately: the same load on both
            runs["before"].append(_cpu_of(old, scene))
            runs["after"].append(_cpu_of(ROOT, scene))
    best = {k: {part: min(r[part] for r in v) for part in PARTS} for k, v in runs.items()}
    return best


# --- real time ---------------------------------------------------------------------------

def _tree_cpu_s(pid: int) -> float:
    """User and system CPU seconds of a process and its children (``/proc``)."""
    total, pids = 0.0, {pid}
    ticks = os.sysconf("SC_CLK_TCK")
    stats = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            stats[int(entry.name)] = (int(fields[1]), int(fields[11]) + int(fields[12]))
    grew = True
    while grew:
        grew = False
        for p, (ppid, _) in stats.items():
            if ppid in pids and p not in pids:
                pids.add(p)
                grew = True
    for p in pids:
        if p in stats:
            total += stats[p][1] / ticks
    return total


class _Mock:
    """``lhlink mock`` with a swarm, as a user starts it; its URIs and what it says."""

    def __init__(self, n: int, processes: int, scene: str | None, card: Path):
        argv = [sys.executable, "-m", "lhlink.cli.main", "mock", "--port", "0", "--card", str(card)]
        if n > 1:
            argv += ["--swarm", str(n), "--processes", str(processes)]
        if scene:
            argv += ["--scene", scene]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.uris: list[str] = []
        self.behind: list[tuple[float, str]] = []
        while len(self.uris) < n:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"the mock stopped: {self.proc.stderr.read()[-2000:]}")
            found = re.search(r"on (udp://[0-9.]+:\d+)", line)
            if found:
                self.uris.append(found.group(1))
        threading.Thread(target=self._listen, daemon=True).start()

    def _listen(self) -> None:
        for line in self.proc.stderr:
            if "behind real time" in line:
                self.behind.append((time.monotonic(), line.strip()))

    def stop(self) -> None:
        self.proc.send_signal(2)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def trial(n: int, flying: bool, processes: int, scene: str | None) -> dict:
    """One swarm of ``n``: its clients connected and logging (flying a square), measured."""
    from cflib.crazyflie.log import LogConfig
    from lhlink.device.link import connect
    from contextlib import ExitStack
    with tempfile.TemporaryDirectory(prefix="lhlink-scale-") as tmp, ExitStack() as stack:
        mock = _Mock(n, processes, scene, Path(tmp) / "cards")
        stack.callback(mock.stop)
        samples = [[] for _ in range(n)]
        devices = []
        for k, uri in enumerate(mock.uris):
            device = stack.enter_context(connect(uri, cache_dir=str(Path(tmp) / "toc")))
            config = LogConfig(name="scale", period_in_ms=1000 // LOG_HZ)
            for name in LOG_VARS:
                config.add_variable(name, "float")
            device.cf.log.add_config(config)
            config.data_received_cb.add_callback(
                lambda ts, data, conf, k=k: samples[k].append((time.monotonic(), ts)))
            config.start()
            devices.append(device)
        if flying:
            for device in devices:
                device.cf.high_level_commander.takeoff(HOVER_M, 2.0)
            time.sleep(2.5)
        for s in samples:
            s.clear()
        start, cpu0 = time.monotonic(), _tree_cpu_s(mock.proc.pid)
        corner = 0
        while time.monotonic() - start < WINDOW_S:
            if flying:
                x, y = SQUARE[corner % len(SQUARE)]
                for device in devices:
                    device.cf.high_level_commander.go_to(x - 0.15, y - 0.15, 0.0, 0.0, 1.0,
                                                         relative=True)
                corner += 1
            time.sleep(1.0)
        wall, cpu = time.monotonic() - start, _tree_cpu_s(mock.proc.pid) - cpu0
        if flying:
            for device in devices:
                device.cf.high_level_commander.land(0.0, 2.0)
            time.sleep(2.5)
        worst = {"rate_hz": float("inf"), "clock_share": float("inf"), "lag_growth_s": 0.0}
        for s in samples:
            if len(s) < 2:
                worst.update(rate_hz=0.0, clock_share=0.0)
                continue
            (w0, t0), (w1, t1) = s[0], s[-1]
            lag = [(w - w0) - (t - t0) / 1000 for w, t in s]
            worst["rate_hz"] = min(worst["rate_hz"], (len(s) - 1) / (w1 - w0))
            worst["clock_share"] = min(worst["clock_share"], (t1 - t0) / 1000 / (w1 - w0))
            worst["lag_growth_s"] = max(worst["lag_growth_s"], lag[-1] - min(lag))
        said = [line for at, line in mock.behind if at >= start]
        kept = (worst["rate_hz"] >= LOG_HZ * KEEPS_RATE and worst["clock_share"] >= KEEPS_RATE
                and worst["lag_growth_s"] < LAG_GROWTH_S and not said)
        return {"n": n, "flying": flying, "kept": kept, "cpu_per_cf_s": cpu / wall / n,
                "said_behind": len(said), **worst}


def realtime_part(sizes, processes: int | None, scene: str | None) -> dict:
    largest = {}
    for flying in (False, True):
        best = 0
        for n in sizes:
            k = processes or min(os.cpu_count() or 1, n)
            result = trial(n, flying, k, scene)
            print(f"  {'flying' if flying else 'grounded':8s} {n:3d} Crazyflies in {k} "
                  f"process(es): {'kept real time' if result['kept'] else 'fell behind'} "
                  f"(log data {result['rate_hz']:.1f} Hz, its clock {result['clock_share']:.0%} "
                  f"of the wall clock's, lag grown {result['lag_growth_s']:.2f} s; the mock "
                  f"{result['cpu_per_cf_s']:.3f} CPU s per Crazyflie per s"
                  + (f"; it said it was behind {result['said_behind']} time(s)"
                     if result["said_behind"] else "") + ")", flush=True)
            if not result["kept"]:
                break
            best = n
        largest["flying" if flying else "grounded"] = best
    return largest


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", help="scene YAML (default: the packaged two-station scene)")
    parser.add_argument("--before", default="main",
                        help="the code to compare with: a git ref (checked out in a temporary "
                             "worktree) or a checkout's folder (default main)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each CPU measurement")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)),
                        help="swarm sizes to try, in order (default %(default)s)")
    parser.add_argument("--processes", type=int, help="processes per swarm (default: the cores)")
    parser.add_argument("--max-load", type=float, default=1.0,
                        help="the real-time part runs only below this 1-minute load average")
    parser.add_argument("--force", action="store_true", help="run the real-time part whatever the load")
    parser.add_argument("--cpu-only", action="store_true", help="the CPU figures only")
    parser.add_argument("--realtime-only", action="store_true", help="the real-time part only")
    parser.add_argument(WRITE_FLAG, action="store_true", help="also write the figures to docs/results.md")
    parser.add_argument("--cpu-child", help=argparse.SUPPRESS)
    parser.add_argument("--serve-child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.cpu_child:
        _cpu_child(args.cpu_child, args.scene)
        return 0
    if args.serve_child:
        _serve_child(args.serve_child, args.scene)
        return 0
    with results("swarm-scale"):
        return measure(args)


def measure(args) -> int:
    scene = str(Path(args.scene).resolve()) if args.scene else None
    shown = Path(scene).relative_to(ROOT) if scene and Path(scene).is_relative_to(ROOT) else scene
    print(f"swarm scale: {os.cpu_count()} cores, scene {shown or 'packaged (two LH2 stations)'}",
          flush=True)
    if not args.realtime_only:
        best = cpu_part(args.before, scene, args.repeat)
        print(f"CPU s per Crazyflie per simulated s (least of {args.repeat}; before: {args.before})")
        for part, what in PARTS.items():
            b, a = best["before"][part], best["after"][part]
            print(f"  {what:26s} before {b:.3f}  after {a:.3f}  ({a / b:.0%} of before)",
                  flush=True)
    if args.cpu_only:
        return 0
    load = os.getloadavg()[0]
    if load > args.max_load and not args.force:
        print(f"real time: skipped, the machine's load is {load:.1f} (over --max-load "
              f"{args.max_load:g}; --force measures what the other load leaves)")
        return 0
    print(f"real time (load {load:.1f} at the start), each member with a cflib client logging "
          f"at {LOG_HZ} Hz:", flush=True)
    largest = realtime_part([int(s) for s in args.sizes.split(",")], args.processes, scene)
    said = {k: str(v) if v else "none of the sizes tried" for k, v in largest.items()}
    print(f"largest swarm in real time: grounded {said['grounded']}, flying {said['flying']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
