"""The mock's hand: the line protocol of its control channel (``lhlink mock --control``).

While a client holds the Crazyflie's link, another process moves the mock's
body by hand over a TCP connection to the mock (loopback only). The mock greets
each connection with :data:`GREETING`; then each line is one command, answered
by one line, ``ok ...`` or ``error: ...``. Lengths are metres, angles degrees,
times simulated seconds, in the Lighthouse frame (z up).

```
place X Y Z [YAW [ROLL PITCH]]   hold the body still there, so turned (default level, yaw 0)
carry SPEED X Y Z [X Y Z ...]    carry it from where it is through the points at SPEED m/s
tilt ROLL PITCH                  hold it where it is, tilted so (its yaw kept)
down                             put it down on the floor below, level, and let go
where                            where it is: ok t=T x=X y=Y z=Z yaw=A roll=B pitch=C state=S
wait SECONDS                     answer once the simulated clock has gone SECONDS on
help                             the commands, in one line
```

``state`` is ``held`` (placed or tilted), ``carried`` (on its way), ``down``
(put down) or ``free`` (the scene's own motion, or its motors). A line that
is no command, or a value out of range, is refused in one line and the
connection stays open.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import FormatError, excerpt

GREETING = "lhlink-mock-hand 1"
"""The first line on every connection: what it is, and the protocol's version."""
MAX_LINE = 4096  # bytes in one command, its newline included
MAX_WAYPOINTS = 200
MAX_SPEED_M_S = 10.0
MAX_WAIT_S = 600.0
PLACE_LIMIT_M = 1000.0  # as a scene's positions
HELP = ("commands: place X Y Z [YAW [ROLL PITCH]] | carry SPEED X Y Z [X Y Z ...] | "
        "tilt ROLL PITCH | down | where | wait SECONDS | help")
STATES = ("held", "carried", "down", "free")
_COUNTS = {"place": (3, 4, 6), "tilt": (2,), "down": (0,), "where": (0,), "wait": (1,),
           "help": (0,)}


class HandCommandError(FormatError):
    """A control line that is no command of the hand's."""


@dataclass(frozen=True)
class Command:
    verb: str
    numbers: tuple = ()

    def line(self) -> str:
        """The command as the client sends it (without its newline)."""
        return " ".join([self.verb, *(repr(float(v)) for v in self.numbers)])


@dataclass(frozen=True)
class Where:
    """A ``where`` answer: the body's pose at simulated time ``t`` and what holds it."""

    t: float
    position: tuple
    yaw_deg: float
    roll_deg: float
    pitch_deg: float
    state: str

    def line(self) -> str:
        x, y, z, yaw, roll, pitch = (v + 0.0 for v in (*self.position, self.yaw_deg,
                                                        self.roll_deg, self.pitch_deg))
        return (f"ok t={self.t:.4f} x={x:.5f} y={y:.5f} z={z:.5f} yaw={yaw:.3f} "
                f"roll={roll:.3f} pitch={pitch:.3f} state={self.state}")


def parse(line: str) -> Command:
    """One control line as a command; HandCommandError says what is wrong with it."""
    words = line.split()
    if not words:
        raise HandCommandError(f"an empty line; {HELP}")
    verb = words[0].lower()
    if verb not in _COUNTS and verb != "carry":
        raise HandCommandError(f"{excerpt(words[0])}: no such command; {HELP}")
    numbers = []
    for word in words[1:]:
        try:
            value = float(word)
        except ValueError:
            raise HandCommandError(f"{verb}: {excerpt(word)} is not a number") from None
        if not math.isfinite(value):
            raise HandCommandError(f"{verb}: {excerpt(word)} is not a finite number")
        numbers.append(value)
    _check(verb, numbers)
    return Command(verb, tuple(numbers))


def _check(verb: str, numbers: list[float]) -> None:
    n = len(numbers)
    if verb == "carry":
        if n < 4 or (n - 1) % 3:
            raise HandCommandError("carry: SPEED then one or more points of three numbers X Y Z")
        if not 0 < numbers[0] <= MAX_SPEED_M_S:
            raise HandCommandError(f"carry: speed {numbers[0]:g} m/s: above 0, at most "
                                   f"{MAX_SPEED_M_S:g}")
        if (n - 1) // 3 > MAX_WAYPOINTS:
            raise HandCommandError(f"carry: {(n - 1) // 3} points; at most {MAX_WAYPOINTS}")
        _positions("carry", numbers[1:])
        return
    if n not in _COUNTS[verb]:
        counts = " or ".join(str(c) for c in _COUNTS[verb])
        raise HandCommandError(f"{verb}: {counts} numbers, not {n}; {HELP}")
    if verb == "place":
        _positions(verb, numbers[:3])
    if verb == "wait" and not 0 <= numbers[0] <= MAX_WAIT_S:
        raise HandCommandError(f"wait: {numbers[0]:g} s: 0 to {MAX_WAIT_S:g}")


def _positions(verb: str, values: list[float]) -> None:
    for value in values:
        if abs(value) > PLACE_LIMIT_M:
            raise HandCommandError(f"{verb}: {value:g} m: within {PLACE_LIMIT_M:g} m of the origin")


def parse_where(line: str) -> Where:
    """A ``where`` answer read back (the client's side)."""
    fields = dict(word.split("=", 1) for word in line.split()[1:] if "=" in word)
    try:
        state = fields["state"]
        if line.split()[:1] != ["ok"] or state not in STATES:
            raise ValueError
        return Where(float(fields["t"]), tuple(float(fields[k]) for k in "xyz"),
                     float(fields["yaw"]), float(fields["roll"]), float(fields["pitch"]), state)
    except (KeyError, ValueError):
        raise HandCommandError(f"not an answer to where: {excerpt(line)}") from None
