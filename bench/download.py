"""Download of a log from the mock, against cflib's own read: over UDP, and over a Crazyradio.

The mock runs in its own process, as a Crazyflie would be its own device.

UDP: the mock emulates 1000 packets/s with 2 ms latency each way; the
link's ceiling is 24 data bytes per packet (24 kB/s). lhlink's pipelined
download is timed on a 1 MB file, cflib's sequential memory read (one
request per reply, as ``Memory.read`` does) on its first 100 kB, both in
this run; then the download again with 5, 20 and 50 % of the read replies lost.
Targets: at least 90 % of the ceiling lossless (85, 70, 40 % with those
losses), at least 2.5x cflib, correct CRC every time.

Radio: cflib's radio driver through a virtual Crazyradio in this process,
the mock on a radio channel, each attempt taking the air's round trip
(2 ms by default, a Crazyradio PA). The polled link carries at most one ACK
payload per round trip, so its ceiling is 1000 / RTT_MS ACK payloads a
second times 24 data bytes each (12 kB/s at 2 ms): every poll must carry a
request up and a reply down. Same file, same round trip for both readers;
then the download again with 5 % of the attempts lost each way. Targets:
lhlink at least 3x cflib and at least 85 % of the ceiling, correct CRC.
"""
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import results

from lhlink.device.download import download_log
from lhlink.device.link import connect
from lhlink.protocol import usdlog
from lhlink.protocol.crtp import Mem
from support import big_log

HERE = Path(__file__).resolve().parent
RATE, LATENCY_MS, SIZE = 1000, 2.0, 1_000_000
CEILING = RATE * Mem.MAX_READ
RADIO, RADIO_SIZE, CFLIB_RADIO_BYTES = "80/2M/E7E7E7E7E7", 300_000, 20_000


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


def measure(loss: float, with_cflib: bool, folder: Path, radio_rtt_ms: float | None = None):
    """One mock process, lhlink's download and optionally cflib's read; over radio with an RTT."""
    size = RADIO_SIZE if radio_rtt_ms else SIZE
    args = [str(size), str(RATE), str(LATENCY_MS), str(loss)]
    if radio_rtt_ms:
        args = [str(size), "0", "0", "0", RADIO, str(radio_rtt_ms), str(loss)]
    server = subprocess.Popen([sys.executable, str(HERE / "_serve_log.py"), *args],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        uri = server.stdout.readline().strip()
        with connect(uri, timeout_s=60, op_timeout_s=30) as device:
            out = folder / f"log-{loss}-{radio_rtt_ms}"
            result = download_log(device, out)
            data = out.read_bytes()
            ok = usdlog.loads(data).crc_ok and data == big_log(size)
            theirs = None
            if with_cflib:
                device.refresh_memories()
                length = CFLIB_RADIO_BYTES if radio_rtt_ms else 100_000
                theirs = cflib_sequential(device, device.memory(Mem.TYPE_USD), length)
    finally:
        server.stdin.close()
        server.wait(10)
    return result.bytes_per_s, ok, theirs


def radio_case(folder: Path) -> None:
    from lhlink.radio import air
    from lhlink.radio.install import install
    os.environ[air.AIR_ENV] = str(folder / "air")
    install(1, seed=1)
    rtt = air.DEFAULT_RTT_MS
    ceiling = 1000 / rtt * Mem.MAX_READ
    ours, ok, theirs = measure(0.0, True, folder, rtt)
    lossy, lossy_ok, _ = measure(0.05, False, folder, rtt)
    print(f"radio: virtual Crazyradio, {rtt:g} ms per attempt; ceiling {ceiling / 1000:.1f} kB/s "
          f"(one 24-byte ACK payload per round trip); log {RADIO_SIZE / 1e6:.2f} MB")
    print(f"lhlink download        {ours / 1000:6.1f} kB/s  ({ours / ceiling:.0%} of ceiling, "
          f"target 85%)  CRC {'ok' if ok else 'BAD'}")
    print(f"cflib sequential read  {theirs / 1000:6.1f} kB/s  (lhlink {ours / theirs:.1f}x, target 3x)")
    print(f"lhlink, 5% attempts lost each way {lossy / 1000:5.1f} kB/s  ({lossy / ceiling:.0%})  "
          f"CRC {'ok' if lossy_ok else 'BAD'}")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.setdefault("XDG_CACHE_HOME", tmp)
        if "--radio-only" not in sys.argv:
            with results("download-udp"):
                udp_case(Path(tmp))
        if "--udp-only" not in sys.argv:
            with results("download-radio"):
                radio_case(Path(tmp))


LOSS_TARGETS = {0.05: 0.85, 0.20: 0.70, 0.50: 0.40}


def udp_case(folder: Path) -> None:
    ours, ok, theirs = measure(0.0, True, folder)
    print(f"link: {RATE} packets/s, {LATENCY_MS:g} ms each way; ceiling {CEILING / 1000:.1f} kB/s; "
          f"log {SIZE / 1e6:.2f} MB")
    print(f"lhlink download        {ours / 1000:6.1f} kB/s  ({ours / CEILING:.0%} of ceiling, "
          f"target 90%)  CRC {'ok' if ok else 'BAD'}")
    print(f"cflib sequential read  {theirs / 1000:6.1f} kB/s  (lhlink {ours / theirs:.1f}x, target 2.5x)")
    for loss, target in LOSS_TARGETS.items():
        lossy, lossy_ok, _ = measure(loss, False, folder)
        print(f"lhlink, {loss:.0%} of replies lost {lossy / 1000:5.1f} kB/s  ({lossy / CEILING:.0%}, "
              f"target {target:.0%})  CRC {'ok' if lossy_ok else 'BAD'}")


if __name__ == "__main__":
    main()
