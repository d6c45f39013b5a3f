"""Fast, verified download of the last closed uSD log over the link (memory type 0x16).

cflib has no element for this memory and reads memories one request at a
time, so each 24-byte reply costs a full round trip plus the card's seek.
This keeps a window of requests in flight through cflib's packet interface,
reissues the ones whose reply was lost, decodes the result and checks its
CRC before anything is kept, and writes the file atomically. A broken
download leaves ``FILE.part`` (the contiguous bytes so far, with a small
``FILE.part.json`` saying what they belong to) for ``--resume``. All three
are written as ``lhlink.protocol.output`` writes every file: never through a
symlink, and an existing ``FILE`` or partial pair only when asked (``force``;
``resume`` for the pair).
"""
from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from lhlink.protocol import output, recording, usdlog
from lhlink.protocol.crtp import Mem
from lhlink.protocol.errors import FormatError, OutputError

from .link import Device, DeviceError

WINDOW = 48  # requests in flight
STALL_S = 4.0  # no reply at all for this long, over STALL_ROUNDS reissues: the link is gone
STALL_ROUNDS = 8
RTO_MIN_S, RTO_MAX_S, RTO_FIRST_S = 0.2, 1.0, 0.4  # reissue timer bounds, and before any sample


class _ReissueTimer:
    """When to give up on a request: RFC 6298's retransmission timeout, from a smoothed round
    trip and its variance (samples only from requests sent once, as Karn's rule says), doubled
    while requests keep timing out. Most losses are found sooner, from the order of the replies;
    the timer catches the rest (the last requests in flight), so it errs on the late side."""

    def __init__(self):
        self.srtt = self.rttvar = None
        self.rto = RTO_FIRST_S
        self.silent_rounds = 0  # reissue rounds since the last reply

    def sample(self, rtt: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt
        self.rto = min(max(self.srtt + 4 * self.rttvar, RTO_MIN_S), RTO_MAX_S)

    def backoff(self) -> None:
        self.rto = min(self.rto * 2, RTO_MAX_S)
        self.silent_rounds += 1


class DownloadCancelled(DeviceError):
    """The user stopped the download; what arrived is kept in ``FILE.part`` for ``--resume``."""


@dataclass
class Result:
    path: Path
    size: int  # bytes, CRC verified (a download that fails it raises)
    seconds: float
    resumed_from: int = 0

    @property
    def bytes_per_s(self) -> float:
        return (self.size - self.resumed_from) / self.seconds if self.seconds else float("inf")


def read_memory(device: Device, mem, start: int = 0, on_progress=None, sink=None,
                cancel: threading.Event | None = None) -> None:
    """Read bytes ``start:mem.size`` of a memory with many requests in flight.

    ``sink(offset, data)`` receives each contiguous piece as soon as it is
    complete, so a broken read keeps everything before the gap. Setting
    ``cancel`` stops the read within one wait (50 ms) with
    :class:`DownloadCancelled`.
    """
    size, mem_id = mem.size, mem.id
    chunks: dict[int, bytes] = {}
    pending: dict[int, tuple[int, float, bool]] = {}  # address -> (send number, time, resent)
    todo = list(range(start, size, Mem.MAX_READ))[::-1]
    lost: set[int] = set()  # pending requests that later replies show were lost
    timer = _ReissueTimer()
    sends = 0
    lock = threading.Condition()
    failure = {}
    contiguous = start

    def request(address: int) -> None:
        """Send outside the lock: on a radio, cflib's send waits for the next poll."""
        pk = CRTPPacket()
        pk.set_header(CRTPPort.MEM, Mem.READ)
        pk.data = struct.pack("<BIB", mem_id, address, min(Mem.MAX_READ, size - address))
        device.cf.send_packet(pk)

    def received(pk) -> None:
        if pk.channel != Mem.READ or len(pk.data) < 6 or pk.data[0] != mem_id:
            return
        address, status = struct.unpack_from("<IB", pk.data, 1)
        with lock:
            if address not in pending:
                return  # a duplicate of a reissued request
            number, sent, resent = pending.pop(address)
            timer.silent_rounds = 0
            if not resent:  # the reply answers this very send: a round trip, and an order
                timer.sample(time.monotonic() - sent)
                # the link keeps order: a request sent before this one, still unanswered, is lost
                lost.update(a for a, (n, _, _) in pending.items() if n < number)
            if status != 0:
                failure["status"] = (address, status)
            else:
                chunks[address] = bytes(pk.data[6:])
            lock.notify_all()

    device.cf.add_port_callback(CRTPPort.MEM, received)
    last_reply = time.monotonic()
    try:
        with lock:
            while contiguous < size:
                now = time.monotonic()
                if cancel is not None and cancel.is_set():
                    raise DownloadCancelled(f"{device.uri}: download stopped at byte {contiguous} "
                                            f"of {size}")
                if failure:
                    address, status = failure["status"]
                    raise DeviceError(f"{device.uri}: the Crazyflie refused reading byte {address} "
                                      f"of the log (status {status}); is logging still on?")
                timed_out = [a for a, (_, sent, _) in pending.items() if now - sent > timer.rto]
                if timed_out and not lost:
                    timer.backoff()
                due = sorted(lost.intersection(pending) | set(timed_out))  # reissues
                lost.clear()
                first = []
                while todo and len(pending) + len(first) < WINDOW:
                    first.append(todo.pop())
                for address in due + first:
                    sends += 1
                    pending[address] = (sends, now, address in pending)
                due += first
                before = len(chunks)
                lock.release()
                try:
                    for address in due:
                        request(address)
                finally:
                    lock.acquire()
                if len(chunks) == before:
                    lock.wait(min(0.05, timer.rto / 2))
                if len(chunks) != before:
                    last_reply = time.monotonic()
                elif time.monotonic() - last_reply > STALL_S and timer.silent_rounds >= STALL_ROUNDS:
                    device.check_link()
                    raise DeviceError(f"{device.uri}: the link went silent at byte {contiguous} of "
                                      f"{size}")
                piece = bytearray()
                while contiguous in chunks:
                    data = chunks.pop(contiguous)
                    piece += data
                    contiguous += len(data)
                if piece:
                    if sink:
                        sink(contiguous - len(piece), bytes(piece))
                    if on_progress:
                        on_progress(len(piece))
    finally:
        device.cf.remove_port_callback(CRTPPort.MEM, received)


def _partial(path: Path) -> tuple[Path, Path]:
    part = path.with_name(path.name + recording.PARTIAL)
    return part, part.with_name(part.name + ".json")


def check_destination(path: Path, force: bool = False, resume: bool = False) -> None:
    """Refuse ``path`` before anything is read: a symlink at it or its partial pair always, the
    file without ``force``, a broken download's pair without ``force`` or ``resume``."""
    output.check(path, force)
    for partial in _partial(Path(path)):
        try:
            output.check(partial, force or resume)
        except OutputError:
            if partial.is_symlink() or partial.is_dir():
                raise
            raise DeviceError(f"{partial} exists, left by a broken download: pass --resume to "
                              "continue it or --force to start over") from None


def _part_record(meta_path: Path) -> dict | None:
    """What ``FILE.part.json`` says ``FILE.part`` belongs to; None when it is damaged (cut
    short by a crash or a full disk, or not written by lhlink)."""
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # unreadable, not UTF-8 or not JSON
        return None
    return meta if isinstance(meta, dict) else None


def download_log(device: Device, path: Path, force: bool = False, resume: bool = False,
                 progress=None, say=lambda text: None,
                 cancel: threading.Event | None = None) -> Result:
    """Download the last closed uSD log into ``path``, verified, never overwriting unasked, never
    through a symlink (:func:`check_destination`).

    ``cancel`` stops it at once (:class:`DownloadCancelled`), keeping ``FILE.part``."""
    path = Path(path)
    part, meta_path = _partial(path)
    check_destination(path, force, resume)
    device.require(params=["usd.logging"], memories=[Mem.TYPE_USD])
    if int(device.get("usd.logging")):
        say("logging was still on: stopping it so the file is closed and readable")
        device.set("usd.logging", 0)
    device.refresh_memories()
    mem = device.memory(Mem.TYPE_USD)
    if mem is None or mem.size == 0:
        raise DeviceError(f"{device.uri}: no closed log on the card since boot (memory 0x16 is empty)")
    out = None
    if resume and part.exists() and meta_path.exists():
        meta = _part_record(meta_path)
        if meta is None:
            say(f"{meta_path} is damaged: {part} cannot be told to be this log; starting over")
        elif meta.get("size") == mem.size and meta.get("uri") == device.uri:
            out = output.reopen(part)
            out.truncate(out.seek(0, 2) // Mem.MAX_READ * Mem.MAX_READ)
            out.seek(0, 2)
        else:
            say(f"{part} belongs to another file; starting over")
    elif resume:
        say(f"nothing to resume at {part}; starting from the beginning")
    start = out.tell() if out else 0
    if out is None:
        path.parent.mkdir(parents=True, exist_ok=True)
        output.check(part, force or resume)  # again: a file may have come meanwhile
        part.unlink(missing_ok=True)  # a regular file (or nothing): the one to start over
        out = output.create(part)
    try:
        output.write(meta_path, json.dumps({"uri": device.uri, "size": mem.size}), force=True)
    except BaseException:
        out.close()
        raise
    t0 = time.monotonic()
    with out:
        def sink(offset, data):
            out.write(data)
            out.flush()
        bar = progress(mem.size, start) if progress else None
        try:
            read_memory(device, mem, start, bar.update if bar else None, sink, cancel)
        finally:
            if bar:
                bar.close()
    seconds = time.monotonic() - t0
    data = part.read_bytes()
    try:
        log = usdlog.loads(data)
    except FormatError as e:
        raise DeviceError(f"downloaded log does not decode ({e}); kept in {part}") from None
    if not log.crc_ok:
        raise DeviceError(f"downloaded log fails its CRC check; kept in {part}")
    try:
        output.place(part, path, force)  # verified: the partial file becomes the file, atomically
    except OutputError as e:
        raise DeviceError(f"{e}; the verified download is kept in {part}") from None
    meta_path.unlink()
    return Result(path, len(data), seconds, start)
