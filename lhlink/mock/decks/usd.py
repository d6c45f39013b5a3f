"""The uSD-card deck: config.txt on a simulated card, event logging through a ring buffer.

``usd.logging`` 1 opens the first free ``<stem>NN``, writes the header and
then every configured event into a ring buffer of the configured size, which
drains to the card at the card's write rate (with the card's stalls, when the
scene asks for them): an event that does not fit is dropped, as onboard.
``usd.logging`` 0 flushes the buffer and writes the CRC. The card links the
firmware build's triggers (:data:`lhlink.protocol.events.BUILD_TRIGGERS`,
their ids in its link order); a ``config.txt`` event the build lacks is
skipped with its variables, and told on the console, as ``usddeck.c`` reads
the file.
"""
from __future__ import annotations

import os
from pathlib import Path

from lhlink.protocol import output, usdconfig
from lhlink.protocol.events import TRIGGERS, event_ids
from lhlink.protocol.errors import ConfigFormatError
from lhlink.protocol.firmware import FIRMWARE_RELEASE
from lhlink.protocol.usdlog import FIXED_FREQUENCY_ID, EventType, Field, LogWriter

from ..variables import USD_LETTER, Registry

CARD_WRITE_BYTES_PER_S = 150_000
VERSION = 2


class CardStalls:
    """When the card stops taking data for a while (its own housekeeping), as the dataset's logs
    show it: a ``fixedFrequency`` gap of 20-110 ms wherever the 2048-byte ring filled during a
    stall. Implied stalls (gap plus the ring's filling time at the log's data rate) of 55-155 ms;
    two in the first 5 kB of nearly every file (at 1.5-2.7 kB and 2.1-5.4 kB), then about one
    per 400 kB up to 512 kB and one per 3 MB after (18 shared logs: 0-3 more in their first
    500 kB, one in the 3 MB after that)."""

    EARLY_KB = ((1.5, 2.7), (2.1, 5.4))
    MEAN_GAP_KB = ((512, 400.0), (float("inf"), 3000.0))  # up to that size: mean kB between stalls
    DURATION_S = (0.055, 0.155)
    WORKING_S = 0.05  # between two stalls the card writes at least this long (the early pairs)

    def __init__(self, rng):
        self.rng = rng
        early = [self.rng.uniform(*kb) * 1024 for kb in self.EARLY_KB]
        self._due = sorted(early)  # byte offsets of the file where the card stalls next
        self._stalled_s = self._working_s = 0.0

    def busy(self, written: int, dt_s: float) -> bool:
        """Whether the card takes no data during the next ``dt_s``, ``written`` bytes into the
        file (a stall starts once that many are in, and lasts its duration)."""
        if self._stalled_s > 0:
            self._stalled_s -= dt_s
            return True
        self._working_s -= dt_s
        if self._working_s <= 0 and written >= self._due[0]:
            self._due.pop(0)
            if not self._due:
                self._due.append(self._next_offset(written))
            self._stalled_s = float(self.rng.uniform(*self.DURATION_S))
            self._working_s = self.WORKING_S
        return False

    def _next_offset(self, written: int) -> float:
        mean_kb = next(mean for upto, mean in self.MEAN_GAP_KB if written < upto * 1024)
        return written + self.rng.exponential(mean_kb * 1024)


class UsdDeck:
    def __init__(self, card: Path, logvars: Registry, console, write_rate=CARD_WRITE_BYTES_PER_S,
                 mounted: bool = True, stalls_rng=None, build: str = FIRMWARE_RELEASE):
        self.card = Path(card)
        self.event_ids = event_ids(build)  # the build's triggers by name, with their ids: what it logs
        self.mounted = mounted  # no deck, no card: usd.canLog stays 0 and logging never starts
        self.logvars = logvars
        self.console = console
        self.write_rate = write_rate
        self._stalls_rng = stalls_rng  # None: a card that never stalls
        self._stalls = None
        self.logging = False
        self.last_closed = b""
        self.last_name: str | None = None
        self.opened: list[str] = []  # every file this deck created on the card, in order
        self.dropped = 0
        self._types: dict[str, tuple[EventType, list]] = {}
        self.mount()

    @property
    def can_log(self) -> bool:
        return self.config is not None

    def mount(self) -> usdconfig.UsdConfig | None:
        """Read the card's ``config.txt`` as the deck does when it starts (or a card is put in):
        ``usd.canLog`` is 1 only when it reads. Problems go to the console, as onboard."""
        self.config = self._read_card()
        return self.config

    def _read_card(self) -> usdconfig.UsdConfig | None:
        path = self.card / "config.txt"
        if not self.mounted or not path.exists():
            return None
        try:
            config = usdconfig.load(path)
        except ConfigFormatError as e:
            self.console(f"uSD: config.txt line {e.line}: {e.reason}\n")
            return None
        for problem in usdconfig.validate(config, known_events=None):  # told below, as onboard
            self.console(f"uSD: config.txt {problem}\n")
        skipped = usdconfig.skipped(config, self.event_ids)
        for block in config.blocks:  # usddeck.c, usdLogTask, as it reads each block
            if block in skipped:  # eventtriggerGetByName found none: the block is skipped
                self.console(f"uSD: Unknown event {block.event}\n")
                continue
            for name in block.variables:
                if self._variable(name) is None:  # logGetVarId found none: line skipped
                    self.console(f"uSD: Unknown log variable {name}\n")
        # a stem that is no plain name (``../x``) would put the logs off the card: not logging
        usable = config.version == usdconfig.VERSION and output.is_safe_name(config.file_stem)
        return config if usable else None

    def _variable(self, name: str):
        """The log variable of this name the card can write, None if the firmware lacks it."""
        var = self.logvars.by_name(name)
        return var if var is not None and var.ctype in USD_LETTER else None

    def set_logging(self, value: int, now_us: int) -> None:
        if value and not self.logging and self.can_log:
            self._start(now_us)
        elif not value and self.logging:
            self._stop()

    def _next_name(self) -> str:
        stem = self.config.file_stem
        n = 0
        while os.path.lexists(self.card / f"{stem}{n:02d}"):  # a dangling symlink is taken too
            n += 1
        return f"{stem}{n:02d}"

    def _start(self, now_us: int) -> None:
        if self.mount() is None:
            return
        types = []
        self._types = {}
        skipped = usdconfig.skipped(self.config, self.event_ids)
        for block in self.config.blocks:
            if block in skipped:
                continue  # with its variables, told when the card was read
            extra = [(n, self._variable(n)) for n in block.variables]
            extra = [(n, v) for n, v in extra if v is not None]
            if block.event == usdconfig.FIXED_FREQUENCY:
                if block.mode == 0:
                    continue
                event_id, payload = FIXED_FREQUENCY_ID, ()
                self.period_us = int(1e6 / max(block.frequency_hz, 1))
                # the uSD task's loop wakes on its period from the Crazyflie's start
                # (usddeck.c's vTaskDelayUntil), logging or not: the next wake-up
                self.next_sample_us = -(-now_us // self.period_us) * self.period_us
            else:
                event_id, payload = self.event_ids[block.event], TRIGGERS[block.event]
            fields = tuple(Field(n, t) for n, t in payload)
            fields += tuple(Field(n, USD_LETTER[v.ctype]) for n, v in extra)
            et = EventType(event_id, block.event, fields)
            types.append(et)
            self._types[block.event] = (et, [v for _, v in extra])
        self.name = self._next_name()
        try:
            self.file = output.create(self.card / self.name)  # never an overwrite, nor a link
        except OSError as e:
            self.console(f"uSD: cannot create {self.name}: {e.strerror or e}\n")
            return
        self.opened.append(self.name)
        self._written = bytearray()
        self._writer = LogWriter(VERSION, types, sink=self._to_card)
        self._ring = bytearray()
        self._stalls = CardStalls(self._stalls_rng) if self._stalls_rng is not None else None
        self.dropped = 0
        self.logging = True
        self.console(f"uSD: logging to {self.name}\n")

    def _to_card(self, data: bytes) -> None:
        self.file.write(data)
        self._written += data

    def _stop(self) -> None:
        self._drain(len(self._ring))
        self._writer.finish()
        self.file.close()
        self.last_closed = bytes(self._written)
        self.last_name = self.name
        self.logging = False
        self.console(f"uSD: closed {self.name}, {len(self.last_closed)} bytes, "
                     f"{self.dropped} events dropped\n")

    def cut(self) -> None:
        """Power lost while logging: what reached the card stays, with no CRC; the ring is lost."""
        self.file.close()
        self.logging = False

    def logs(self, name: str) -> bool:
        """Whether an event of this name would be logged now (a deck skips what none reads)."""
        return self.logging and name in self._types

    def event(self, name: str, now_us: int, payload=()) -> None:
        """Log an event if it is configured, with its extra variables' current values."""
        if not self.logs(name):
            return
        _, extra = self._types[name]
        record = self._writer.record(name, now_us, list(payload) + [v.get() for v in extra])
        if len(self._ring) + len(record) > self.config.buffer_size:
            self.dropped += 1  # ring buffer full: the firmware drops the event
            return
        self._ring += record

    def next_sample_ms(self, now_us: int) -> int | None:
        """The millisecond of the next ``fixedFrequency`` sample if it is due by ``now_us``."""
        if self.logging and usdconfig.FIXED_FREQUENCY in self._types \
                and self.next_sample_us <= now_us:
            return self.next_sample_us // 1000
        return None

    def advance(self, now_us: int, dt_s: float) -> None:
        if not self.logging:
            return
        if usdconfig.FIXED_FREQUENCY in self._types:
            while self.next_sample_us <= now_us:
                self.event(usdconfig.FIXED_FREQUENCY, self.next_sample_us)
                self.next_sample_us += self.period_us
        if self._stalls is not None and self._stalls.busy(len(self._written), dt_s):
            return  # the card busy: the ring only fills
        self._drain(int(self.write_rate * dt_s))

    def _drain(self, n: int) -> None:
        chunk = bytes(self._ring[:n])
        del self._ring[:n]
        if chunk:
            self._writer.write(chunk)
