"""Recording a swarm: the paper's protocol on several Crazyflies at once, one thread each.

Every Crazyflie is connected first; then each runs :func:`.session.run_session`
in a thread of its own (cflib's links are independent; on one Crazyradio
cflib's shared radio thread interleaves their packets), and the threads wait
for each other twice: once every Crazyflie has passed its checks (so none
starts logging unless all can), and once every one logs with its LEDs on
(so the flights start together); the pattern's set points are sent to the
swarm's high-level commander group (:data:`SWARM_GROUP`), each with the
member's offset, and every set point waits for all. Each Crazyflie's log and motion-capture
track share their own LED event, as for one. A failure on one (a check, a
lost link) or an interrupt stops them all: each lands, switches its LEDs and
logging off, and downloads what it logged, concurrently with the others,
into ``OUT/NAME``. ``OUT/swarm.txt`` lists the members (a swarm file).
"""
from __future__ import annotations

import threading
import time
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Callable

from lhlink.protocol import output
from lhlink.protocol import swarm as swarm_file
from lhlink.protocol.swarm import Member

from ..errors import LhlinkError
from .link import Device
from .session import SessionOptions, run_session

SYNC_TIMEOUT_S = 60.0
SWARM_GROUP = 0b1
"""The high-level commander group a recording swarm's members join; the pattern's commands are
addressed to it (and landing when leaving, to every group, whatever a user's script set)."""


class SwarmError(LhlinkError):
    """One or more members failed; the message names each."""


class _SwarmBrokeUp(SwarmError):
    """A member's meeting point that will not be reached: another member failed first."""


def run_swarm(members: list[Member], connect: Callable[[str], object], options: SessionOptions,
              stop: threading.Event | None = None, say=lambda text: None,
              progress: Callable[[str], Callable] | None = None, on_clock=None,
              abort: threading.Event | None = None) -> dict[str, dict]:
    """Record ``members`` together into ``options.out/NAME``; returns each one's session record.

    ``connect(uri)`` is a context manager yielding a :class:`Device`; ``progress(name)``
    makes the byte progress bars of that member's downloads; ``on_clock(ms)`` hears the
    first member's clock while recording; ``stop`` and ``abort`` are
    :func:`.session.run_session`'s, for every member."""
    swarm_file.check(members)
    stop = stop or threading.Event()
    out = Path(options.out)
    # the folder's own description of its members, rewritten by each swarm session
    output.write(out / swarm_file.FILE_NAME, swarm_file.dumps(members), force=True)
    barrier = threading.Barrier(len(members))
    records: dict[str, dict] = {}
    failures: dict[str, str] = {}

    def sync(step: str) -> None:
        try:
            barrier.wait(SYNC_TIMEOUT_S)
        except threading.BrokenBarrierError:
            raise _SwarmBrokeUp(f"the swarm broke up before '{step}'") from None

    def member_session(member: Member, device: Device) -> None:
        tell = lambda text: say(f"{member.name}: {text}")  # noqa: E731
        try:
            records[member.name] = run_session(
                device, replace(options, out=out / member.name, offset=member.offset,
                                group_mask=SWARM_GROUP), stop, tell,
                progress(member.name) if progress else None,
                on_clock if member is members[0] else None, sync=sync, abort=abort)
        except _SwarmBrokeUp:  # another member failed (that failure is the one to report)
            stop.set()
        except Exception as e:  # one member's failure stops the others, who keep their logs
            failures[member.name] = str(e)
            stop.set()
            barrier.abort()

    with ExitStack() as links:
        devices = [links.enter_context(connect(m.uri)) for m in members]
        threads = [threading.Thread(target=member_session, args=(m, d), name=f"swarm-{m.name}")
                   for m, d in zip(members, devices)]
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():  # the main thread stays responsive to Ctrl-C, and not in
                time.sleep(0.2)  # Thread.join when it comes (python/cpython#90882)
    if not failures and len(records) < len(members):  # the barrier timed out
        failures = {m.name: f"did not reach the swarm's next step within {SYNC_TIMEOUT_S:g} s"
                    for m in members if m.name not in records}
    if failures:
        raise SwarmError("; ".join(f"{name}: {why}" for name, why in failures.items()))
    return records
