"""Bench helper: a mock in its own process whose last closed uSD file is a synthetic log.

Usage: python bench/_serve_log.py SIZE RATE LATENCY_MS LOSS; prints the URI, serves until
stdin closes. Simulated time stands still (speed 0) so the mock spends its CPU on the link.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from lhlink.mock.server import LinkSettings, MockServer  # noqa: E402
from test_device import big_log  # noqa: E402

size, rate, latency, loss = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
with MockServer(port=0, speed=0.0, link=LinkSettings(rate, latency, loss, seed=7)) as mock:
    mock.cf.usd.last_closed = big_log(size)
    print(mock.uri, flush=True)
    sys.stdin.read()
