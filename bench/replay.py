"""Crossing-beam replay of the largest shared crossing-beam log, against the log's real duration.

The replay (calibration correction of every raw angle, free-running and
oracle estimates) is timed alone, best of several runs; decoding is not
included. Target: at least 1000x faster than real time.
"""
from _common import best_time, largest_log, results

from lhlink.estimate.crossing_beam_replay import replay


def main() -> None:
    path, log, system = largest_log("*crossingBeam*/log[0-9][0-9]")
    t = log["lhAngle"].timestamp_ms
    duration_s = (t[-1] - t[0]) / 1000
    elapsed = best_time(lambda: replay(log, system), repeat=5)
    print(f"{path.parent.name}/{path.name}: {len(t)} raw angles over {duration_s:.1f} s")
    print(f"replay        {elapsed * 1e3:8.1f} ms")
    print(f"speed         {duration_s / elapsed:8.0f}x real time  (target 1000x)")


if __name__ == "__main__":
    with results("replay"):
        main()
