"""Decode time of the largest shared log: vectorised decoder vs the per-record reader.

Both run in this process on the same bytes (read once); the figure is the
ratio of the best of several runs each. Target: at least 20x.
"""
from _common import best_time, dataset_root, results

from lhlink.protocol.usdlog import loads
import usdlog_oracle


def main() -> None:
    path = max(dataset_root().glob("*/log[0-9][0-9]"), key=lambda p: p.stat().st_size)
    data = path.read_bytes()
    fast = best_time(lambda: loads(data))
    slow = best_time(lambda: usdlog_oracle.read(data), repeat=3)
    records = loads(data).record_count
    print(f"{path.parent.name}/{path.name}: {len(data) / 1e6:.1f} MB, {records} records")
    print(f"per-record reader {slow * 1e3:8.1f} ms")
    print(f"lhlink decode     {fast * 1e3:8.1f} ms   ({len(data) / fast / 1e6:.0f} MB/s)")
    print(f"ratio             {slow / fast:8.1f}x  (target 20x)")


if __name__ == "__main__":
    with results("decode"):
        main()
