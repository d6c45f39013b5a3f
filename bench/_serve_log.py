"""Bench helper: a mock in its own process whose last closed uSD file is a synthetic log.

Usage: python bench/_serve_log.py SIZE RATE LATENCY_MS LOSS [RADIO RTT_MS AIR_LOSS]; prints the
URI (the radio one when RADIO, e.g. 80/2M/E7E7E7E7E7, is given), serves until stdin closes.
Simulated time stands still (speed 0) so the mock spends its CPU on the link.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from lhlink.radio.air import AirConditions, RadioAddress  # noqa: E402
from lhlink.mock.server import LinkSettings, MockServer  # noqa: E402
from support import big_log  # noqa: E402

size, rate, latency, loss = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
radio = RadioAddress.parse(sys.argv[5]) if len(sys.argv) > 5 else None
conditions = AirConditions(float(sys.argv[6]), float(sys.argv[7]), float(sys.argv[7])) if radio else None
with MockServer(port=0, speed=0.0, link=LinkSettings(rate or None, latency, loss, seed=7),
                radio=radio, conditions=conditions) as mock:
    mock.cf.usd.last_closed = big_log(size)
    print(mock.radio_uri or mock.uri, flush=True)
    sys.stdin.read()
