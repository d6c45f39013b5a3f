"""Four logs downloaded at once from four mock Crazyflies, through one virtual Crazyradio, then two.

Each mock runs in its own process (bench/_serve_log.py, simulated time
standing still) at radio://N/20/2M/E7E7E7E701..04; the downloads run in
threads of this process, each on its own cflib link (cflib's shared radio
thread interleaves the links of one dongle). The ceiling of one dongle is
what the polled link carries: one 24-byte ACK payload per attempt, an
attempt per round trip (1000 / RTT_MS a second, 12 kB/s at the default
2 ms), whichever Crazyflie it is addressed to. Targets: one dongle at least
85 % of its ceiling in total; two dongles (two Crazyflies each) at least
1.7x one dongle's total. Every file is checked against what the mock served.
"""
import os
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from pathlib import Path

from _common import results

from lhlink.device.download import download_log
from lhlink.device.link import connect
from lhlink.radio import air
from lhlink.radio.install import install
from lhlink.protocol.crtp import Mem
from support import big_log

HERE = Path(__file__).resolve().parent
SIZE, DRONES = 100_000, 4
FIRST = air.RadioAddress.parse("20/2M/E7E7E7E701")


def serve(k: int):
    radio = FIRST.with_address_offset(k)
    return subprocess.Popen([sys.executable, str(HERE / "_serve_log.py"), str(SIZE), "0", "0", "0",
                             str(radio), str(air.DEFAULT_RTT_MS), "0"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def download_all(uris: list[str], folder: Path) -> tuple[float, bool]:
    """Total bytes per second of downloading every URI's log at once, and whether all match."""
    expected = big_log(SIZE)
    with ExitStack() as links:
        devices = [links.enter_context(connect(uri, timeout_s=120, op_timeout_s=60)) for uri in uris]
        outs = [folder / f"log-{len(set(u.split('/')[2] for u in uris))}-{k}" for k in range(len(uris))]
        threads = [threading.Thread(target=download_log, args=(d, out)) for d, out in zip(devices, outs)]
        start = time.monotonic()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        elapsed = time.monotonic() - start
    ok = all(out.exists() and out.read_bytes() == expected for out in outs)
    return len(uris) * SIZE / elapsed, ok


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        os.environ[air.AIR_ENV] = str(folder / "air")
        os.environ.setdefault("XDG_CACHE_HOME", tmp)
        install(2, seed=1)
        servers = [serve(k) for k in range(DRONES)]
        try:
            uris = [s.stdout.readline().strip() for s in servers]
            ceiling = 1000 / air.DEFAULT_RTT_MS * Mem.MAX_READ
            one, one_ok = download_all(uris, folder)
            two_uris = [uri.replace("radio://0/", f"radio://{k // 2}/") for k, uri in enumerate(uris)]
            two, two_ok = download_all(two_uris, folder)
        finally:
            for server in servers:
                server.stdin.close()
                server.wait(10)
    print(f"{DRONES} logs of {SIZE / 1000:.0f} kB at once; one dongle's ceiling "
          f"{ceiling / 1000:.1f} kB/s ({air.DEFAULT_RTT_MS:g} ms per attempt, 24 bytes per ACK)")
    print(f"one dongle   {one / 1000:6.1f} kB/s in total  ({one / ceiling:.0%} of its ceiling, "
          f"target 85%)  files {'ok' if one_ok else 'BAD'}")
    print(f"two dongles  {two / 1000:6.1f} kB/s in total  ({two / one:.2f}x one dongle, target 1.7x)"
          f"  files {'ok' if two_ok else 'BAD'}")


if __name__ == "__main__":
    with results("swarm-download"):
        main()
