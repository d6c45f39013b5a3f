"""What goes wrong inside a running mock without stopping it: counted, and said once.

A Crazyflie never stops answering because of what one packet held or what one
step of its simulation computed. The mock drops that packet, or skips that step
of that part (the estimator, a deck, the flight controller), and goes on
serving; the failure is counted here and told in one line on stderr. A kind of
packet failure is told the first time only (a fuzzer's thousand datagrams give
one line each kind); a simulation part's failure once per episode, failures of
that part less than :data:`QUIET_S` of simulated time apart (an estimator that
fails at every tick gives one line, not a line per tick). Falling behind real
time is an episode too.
"""
from __future__ import annotations

import sys
from collections import Counter

BEHIND_S = 0.25
"""Real seconds the simulated clock may lag the wall clock before the mock says it is behind."""
CAUGHT_UP_S = BEHIND_S / 2  # a lag below this ends the episode (no line for each wobble)
QUIET_S = 1.0
"""Simulated seconds without a failure of a part that end its failing episode."""


def to_stderr(line: str) -> None:
    """The process's own stderr: the mock may run beside a command in one process (the demo,
    tests) whose captured stderr is that command's, not the mock's."""
    print(line, file=sys.__stderr__ or sys.stderr, flush=True)


class Health:
    """Counts of packets dropped (``dropped_packets[what]``), of simulation steps skipped
    (``failed_steps[part]``) and of episodes behind real time (``behind_count``); ``say``
    takes each line told (``lhlink mock: ...``)."""

    def __init__(self, say=to_stderr):
        self.say = say
        self.dropped_packets: Counter = Counter()  # what was dropped -> how many
        self.failed_steps: Counter = Counter()  # simulation part -> steps skipped
        self.behind_count = 0
        self.worst_lag_s = 0.0
        self._told: set = set()
        self._last_failed: dict = {}  # part -> simulated time of its last failure
        self._behind = False

    def dropped(self, what: str, error: Exception) -> None:
        """A packet or datagram (``what``: "a packet on port 13 channel 0") dropped because
        taking it failed: counted; told the first time for its kind and error."""
        self.dropped_packets[what] += 1
        kind = (what, type(error).__name__)
        if kind not in self._told:
            self._told.add(kind)
            self.say(f"lhlink mock: dropped {what}: {_named(error)} (said once for this kind; "
                     "the mock goes on)")

    def failed(self, part: str, error: Exception, t_s: float) -> None:
        """A step of a simulation part failed and was skipped: counted; told once an episode."""
        self.failed_steps[part] += 1
        last = self._last_failed.get(part)
        self._last_failed[part] = t_s
        if last is None or t_s - last >= QUIET_S:
            self.say(f"lhlink mock: the {part} failed at simulated time {t_s:.3f} s: "
                     f"{_named(error)}; its step skipped, the mock goes on (said again after "
                     f"{QUIET_S:g} s without it failing)")

    def stopped(self, part: str) -> None:
        """A part whose failed step did not move its schedule on: stopped, or it would fail at
        that instant for ever."""
        self.say(f"lhlink mock: the {part} stopped until the Crazyflie reboots (its failed step "
                 "would come again at the same instant)")

    def pace(self, lag_s: float, t_s: float) -> None:
        """How far the simulated clock lags the wall clock (real seconds) once it has caught up
        with the time it was asked for; an episode begins above :data:`BEHIND_S`."""
        self.worst_lag_s = max(self.worst_lag_s, lag_s)
        if not self._behind and lag_s > BEHIND_S:
            self._behind = True
            self.behind_count += 1
            self.say(f"lhlink mock: the simulation is {lag_s:.2f} s behind real time at "
                     f"simulated time {t_s:.1f} s (the machine is too busy for it); replies "
                     "and log data come late until it catches up")
        elif self._behind and lag_s < CAUGHT_UP_S:
            self._behind = False

    @property
    def behind(self) -> bool:
        return self._behind


def _named(error: Exception) -> str:
    text = str(error)
    text = text if len(text) <= 200 else text[:200] + "..."
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
