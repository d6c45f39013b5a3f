"""The uSD-card deck's ``config.txt``: what to log, how often, and into which file.

The deck reads the file line by line: whitespace is stripped and ``#`` starts
a comment. Four header lines (version, ring-buffer bytes, file-name stem,
enable on start-up) are followed by blocks: ``on:fixedFrequency`` with its
frequency, mode and variables, or ``on:<event>`` with extra variables.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field

from . import output
from .errors import ConfigFormatError, excerpt

from .events import FIXED_FREQUENCY, TRIGGERS

VERSION = 1
MAX_EVENTS = 20
MAX_VARIABLES = 20
FIXED_FREQUENCY_MODES = {0: "disabled", 1: "synchronous with the stabilizer loop", 2: "asynchronous"}
KNOWN_EVENTS = frozenset(TRIGGERS)
"""Every event some firmware build links: what :func:`validate` knows unless told a build's."""


@dataclass
class EventBlock:
    """``on:<event>`` and the log variables written with each occurrence."""

    event: str
    variables: list[str] = field(default_factory=list)
    frequency_hz: int | None = None  # fixedFrequency only
    mode: int | None = None  # fixedFrequency only
    line: int = 0  # where the block starts, for messages
    variable_lines: list[int] = field(default_factory=list)  # each variable's line, if parsed


@dataclass
class UsdConfig:
    version: int = VERSION
    buffer_size: int = 1024
    file_stem: str = "log"
    enable_on_startup: bool = False
    blocks: list[EventBlock] = field(default_factory=list)

    def block(self, event: str) -> EventBlock | None:
        return next((b for b in self.blocks if b.event == event), None)


@dataclass(frozen=True)
class Problem:
    """Something the firmware would skip or refuse, with the line it is on."""

    line: int
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}"


def _content_lines(text: str) -> list[tuple[int, str]]:
    lines = []
    for number, raw in enumerate(text.splitlines(), start=1):
        content = "".join(raw.split("#", 1)[0].split())
        if content:
            lines.append((number, content))
    return lines


def load(path: str | os.PathLike) -> UsdConfig:
    """Read a ``config.txt`` (see :func:`loads`); its path prefixes any error."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        return loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigFormatError(f"not UTF-8 text (byte {e.start})",
                                data[:e.start].count(b"\n") + 1, str(path)) from None
    except ConfigFormatError as e:
        raise ConfigFormatError(e.reason, e.line, str(path)) from None


def dump(config: UsdConfig, path: str | os.PathLike, force: bool = False) -> None:
    output.write(path, dumps(config), force)


def loads(text: str) -> UsdConfig:
    """Parse a config's text; a line the deck could not read raises ConfigFormatError."""
    lines = _content_lines(text)
    if len(lines) < 4:
        raise ConfigFormatError("expected version, buffer size, file name and enable lines",
                                lines[-1][0] if lines else 1)
    (ln_v, v), (ln_b, b), (ln_n, name), (ln_e, e) = lines[:4]
    config = UsdConfig(version=_int(v, ln_v, "version"), buffer_size=_int(b, ln_b, "buffer size"),
                       file_stem=name, enable_on_startup=_int(e, ln_e, "enable flag") != 0)
    rest = lines[4:]
    i = 0
    while i < len(rest):
        number, content = rest[i]
        if not content.startswith("on:"):
            raise ConfigFormatError(f"expected 'on:<event>', got {excerpt(content)!r}", number)
        block = EventBlock(content[3:], line=number)
        i += 1
        if block.event == FIXED_FREQUENCY:
            if i + 2 > len(rest):
                raise ConfigFormatError("on:fixedFrequency needs a frequency and a mode line", number)
            block.frequency_hz = _int(rest[i][1], rest[i][0], "frequency")
            block.mode = _int(rest[i + 1][1], rest[i + 1][0], "mode")
            i += 2
        while i < len(rest) and not rest[i][1].startswith("on:"):
            block.variables.append(rest[i][1])
            block.variable_lines.append(rest[i][0])
            i += 1
        config.blocks.append(block)
    return config


def dumps(config: UsdConfig) -> str:
    """Write a config in the layout of the shared examples, with comments."""
    out = [f"{config.version}     # version",
           f"{config.buffer_size}  # buffer size in bytes",
           f"{config.file_stem}   # file name",
           f"{int(config.enable_on_startup)}     # enable on startup (0/1)"]
    for block in config.blocks:
        out.append(f"on:{block.event}")
        if block.event == FIXED_FREQUENCY:
            out.append(f"{block.frequency_hz}   # frequency")
            out.append(f"{block.mode}     # mode (0: disabled, 1: synchronous stabilizer, "
                       "2: asynchronous)")
        out.extend(block.variables)
    return "\n".join(out) + "\n"


def validate(config: UsdConfig, known_events=KNOWN_EVENTS,
             known_variables: set[str] | None = None) -> list[Problem]:
    """What the firmware would skip or refuse: unknown or over-limit entries.

    ``known_variables`` (``group.name`` strings, e.g. from a Crazyflie's log
    TOC) enables the check of variable names; without it only their form is
    checked.
    """
    problems = []
    if config.version != VERSION:
        problems.append(Problem(1, f"version {config.version} is not supported (must be {VERSION})"))
    if config.buffer_size <= 0:
        problems.append(Problem(2, "buffer size must be positive"))
    if not config.file_stem:
        problems.append(Problem(3, "empty file name"))
    elif not output.is_safe_name(config.file_stem):
        problems.append(Problem(3, f"file name {config.file_stem[:40]!r} is not a plain file "
                                   "name (letters, digits and _.- only, not starting with a dot)"))
    events = [b for b in config.blocks if b.event != FIXED_FREQUENCY]
    if len(events) > MAX_EVENTS:
        problems.append(Problem(events[MAX_EVENTS].line,
                                f"{len(events)} events, at most {MAX_EVENTS} are logged"))
    seen = set()
    for block in config.blocks:
        event = excerpt(block.event)
        if block.event in seen:
            problems.append(Problem(block.line, f"event {event!r} configured twice"))
        seen.add(block.event)
        if block.event == FIXED_FREQUENCY:
            if block.mode not in FIXED_FREQUENCY_MODES:
                problems.append(Problem(block.line, f"fixedFrequency mode {block.mode} is not 0, 1 or 2"))
            if not block.frequency_hz or block.frequency_hz <= 0:
                problems.append(Problem(block.line, "fixedFrequency frequency must be positive"))
        elif known_events is not None and block.event not in known_events:
            problems.append(Problem(block.line, f"unknown event {event!r} (skipped by the firmware)"))
        if len(block.variables) > MAX_VARIABLES:
            problems.append(Problem(block.line, f"event {event!r} has {len(block.variables)} "
                                                f"variables, at most {MAX_VARIABLES} are logged"))
        lines = block.variable_lines or [block.line] * len(block.variables)
        for var, at in zip(block.variables, lines):
            group, _, name = var.partition(".")
            if not group or not name:
                problems.append(Problem(at, f"variable {excerpt(var)!r} is not group.name"))
            elif known_variables is not None and var not in known_variables:
                problems.append(Problem(at, f"unknown variable {excerpt(var)!r} "
                                            "(skipped by the firmware)"))
    return problems


def skipped(config: UsdConfig, linked: Iterable[str]) -> list[EventBlock]:
    """The ``on:<event>`` blocks a firmware linking the triggers ``linked`` (a build's:
    :data:`~.events.BUILD_TRIGGERS`) skips, their variables with them: ``usddeck.c``
    (usdLogTask, 2021 and 2026.08 alike) finds no trigger of that name, prints
    ``Unknown event <name>`` and reads on to the next ``on:`` line."""
    names = set(linked)
    return [b for b in config.blocks if b.event != FIXED_FREQUENCY and b.event not in names]


def _int(text: str, line: int, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConfigFormatError(f"{what} {excerpt(text)!r} is not an integer", line) from None
