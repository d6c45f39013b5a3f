"""Offline EKF replay of the largest shared Kalman log, against the log's real duration.

Times ``replay_ekf`` (warm-start pass included) best of three; decoding is
not included. Target: at least 20x faster than real time.
"""
from _common import best_time, largest_log, results

from lhlink.estimate.ekf_replay import replay_ekf


def main() -> None:
    path, log, system = largest_log("*kalman*/log[0-9][0-9]")
    t = log["fixedFrequency"].timestamp_ms
    duration_s = (t[-1] - t[0]) / 1000
    elapsed = best_time(lambda: replay_ekf(log, system), repeat=3)
    print(f"{path.parent.name}/{path.name}: {len(log['lhAngle'])} sweeps, {len(t)} IMU samples "
          f"over {duration_s:.1f} s")
    print(f"EKF replay    {elapsed:8.2f} s")
    print(f"speed         {duration_s / elapsed:8.1f}x real time  (target 20x)")


if __name__ == "__main__":
    with results("ekf"):
        main()
