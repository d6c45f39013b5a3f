"""Download of a 1 MB log from the mock over an emulated radio link, against cflib's own read.

The mock runs in its own process, as a Crazyflie would be its own device. It emulates 1000 packets/s with 2 ms latency each way; the link's
ceiling is 24 data bytes per packet (24 kB/s). lhlink's pipelined download
is timed on the whole file, cflib's sequential memory read (one request per
reply, as ``Memory.read`` does) on the first 100 kB of the same file, both in
this run; then the download again with 5 % of the read replies lost.
Targets: at least 90 % of the ceiling, at least 2.5x cflib, correct CRC.
"""
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "tests"))

from lhlink.device.download import download_log  # noqa: E402
from lhlink.device.link import connect  # noqa: E402
from lhlink.protocol import usdlog  # noqa: E402
from lhlink.protocol.crtp import Mem  # noqa: E402
from test_device import big_log  # noqa: E402

RATE, LATENCY_MS, SIZE = 1000, 2.0, 1_000_000
CEILING = RATE * Mem.MAX_READ


def cflib_sequential(device, mem, length: int) -> float:
    done = threading.Event()

    def finished(m, addr, data):
        if m.id == mem.id:
            done.set()

    device.cf.mem.mem_read_cb.add_callback(finished)
    start = time.monotonic()
    device.cf.mem.read(mem, 0, length)
    done.wait(600)
    return length / (time.monotonic() - start)


def measure(loss: float, with_cflib: bool, folder: Path):
    server = subprocess.Popen([sys.executable, str(HERE / "_serve_log.py"), str(SIZE), str(RATE),
                               str(LATENCY_MS), str(loss)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        uri = server.stdout.readline().strip()
        with connect(uri, op_timeout_s=30) as device:
            out = folder / f"log-{loss}"
            result = download_log(device, out)
            data = out.read_bytes()
            ok = usdlog.loads(data).crc_ok and data == big_log(SIZE)
            theirs = None
            if with_cflib:
                device.refresh_memories()
                theirs = cflib_sequential(device, device.memory(Mem.TYPE_USD), 100_000)
    finally:
        server.stdin.close()
        server.wait(10)
    return result.bytes_per_s, ok, theirs


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.setdefault("XDG_CACHE_HOME", tmp)
        ours, ok, theirs = measure(0.0, True, Path(tmp))
        lossy, lossy_ok, _ = measure(0.05, False, Path(tmp))
    print(f"link: {RATE} packets/s, {LATENCY_MS:g} ms each way; ceiling {CEILING / 1000:.1f} kB/s; "
          f"log {SIZE / 1e6:.2f} MB")
    print(f"lhlink download        {ours / 1000:6.1f} kB/s  ({ours / CEILING:.0%} of ceiling, "
          f"target 90%)  CRC {'ok' if ok else 'BAD'}")
    print(f"cflib sequential read  {theirs / 1000:6.1f} kB/s  (lhlink {ours / theirs:.1f}x, target 2.5x)")
    print(f"lhlink, 5% replies lost {lossy / 1000:5.1f} kB/s  ({lossy / CEILING:.0%})  "
          f"CRC {'ok' if lossy_ok else 'BAD'}")


if __name__ == "__main__":
    main()
