"""The supervisor: the firmware's state machine over condition bits (``supervisor_state_machine.c``).

Each update the conditions (armed, flying, tumbled, setpoint age, emergency
stop, crashed, timeouts) are evaluated and the first matching transition of
the current state is taken, exactly as the firmware's table lists them. The
state decides whether motors may run, and the setpoint override: level out
on a stale setpoint (the commander watchdog's 500 ms), motors off in every
state that is not flying or about to. The info bitfield is what the
supervisor port and ``supervisor.info`` report.
"""
from __future__ import annotations

from dataclasses import dataclass

(NOT_INITIALIZED, PRE_FLIGHT_NOT_PASSED, PRE_FLIGHT_PASSED, ARMING, READY_TO_FLY, FLYING, LANDED,
 RESET, WARNING_LEVEL_OUT, EXCEPT_FREE_FALL, LOCKED, CRASHED) = range(12)
STATE_NAMES = ("Not initialized", "Pre-flight checks not passed", "Pre-flight checks passed",
               "Arming", "Ready to fly", "Flying", "Landed", "Reset", "Warning, level out",
               "Exception, free fall", "Locked", "Crashed")

(ARMED, IS_FLYING, IS_TUMBLED, WDT_WARNING, WDT_TIMEOUT, EMERGENCY_STOP, IS_CRASHED,
 PREFLIGHT_TIMEOUT, LANDING_TIMEOUT, DECK_FAULT, RPM_AT_ARMING_VALID, SPINUP_TIMEOUT,
 MOTORS_NOT_RESPONDING) = (1 << i for i in range(13))
NONE = 0
ALL, ANY, ALWAYS, NEVER = range(4)

AUTO_ARMING = True  # CONFIG_MOTORS_REQUIRE_ARMING is not set in the default build
WDT_STABILIZE_S, WDT_SHUTDOWN_S = 0.5, 2.0
IS_FLYING_HYSTERESIS_S = 2.0
TILT_ACC_Z, TILT_TIME_S = 0.5, 1.0
UPSIDE_DOWN_ACC_Z, UPSIDE_DOWN_TIME_S = -0.2, 0.1
PREFLIGHT_TIMEOUT_S, LANDING_TIMEOUT_S, SPINUP_TIMEOUT_S = 30.0, 3.0, 2.0


@dataclass(frozen=True)
class Transition:
    new_state: int
    triggers: int = NONE
    negated_triggers: int = NONE
    trigger_combiner: int = ALWAYS
    blockers: int = NONE
    negated_blockers: int = NONE
    blocker_combiner: int = NEVER


T = Transition
TRANSITIONS = {
    NOT_INITIALIZED: [T(PRE_FLIGHT_NOT_PASSED)],
    PRE_FLIGHT_NOT_PASSED: [
        T(EXCEPT_FREE_FALL, EMERGENCY_STOP, trigger_combiner=ANY),
        T(PRE_FLIGHT_PASSED, blockers=IS_TUMBLED | DECK_FAULT, blocker_combiner=ANY)],
    PRE_FLIGHT_PASSED: [
        T(EXCEPT_FREE_FALL, EMERGENCY_STOP, trigger_combiner=ANY),
        T(PRE_FLIGHT_NOT_PASSED, IS_TUMBLED | DECK_FAULT, trigger_combiner=ANY),
        T(ARMING, ARMED, trigger_combiner=ALL, blockers=IS_TUMBLED, blocker_combiner=ANY)],
    ARMING: [
        T(EXCEPT_FREE_FALL, EMERGENCY_STOP, trigger_combiner=ANY),
        T(PRE_FLIGHT_NOT_PASSED, IS_TUMBLED | SPINUP_TIMEOUT, ARMED, ANY),
        T(READY_TO_FLY, RPM_AT_ARMING_VALID, trigger_combiner=ALL)],
    READY_TO_FLY: [
        T(EXCEPT_FREE_FALL, EMERGENCY_STOP | MOTORS_NOT_RESPONDING, trigger_combiner=ANY),
        T(PRE_FLIGHT_NOT_PASSED, IS_TUMBLED | PREFLIGHT_TIMEOUT | DECK_FAULT, ARMED, ANY),
        T(FLYING, IS_FLYING, trigger_combiner=ALL)],
    FLYING: [
        T(EXCEPT_FREE_FALL, WDT_TIMEOUT | EMERGENCY_STOP | DECK_FAULT | MOTORS_NOT_RESPONDING,
          trigger_combiner=ANY),
        T(CRASHED, IS_TUMBLED, trigger_combiner=ANY),
        T(RESET, NONE, ARMED, ALL),
        T(WARNING_LEVEL_OUT, WDT_WARNING, trigger_combiner=ALL),
        T(LANDED, NONE, IS_FLYING, ALL)],
    LANDED: [
        T(RESET, LANDING_TIMEOUT, ARMED, ANY),
        T(EXCEPT_FREE_FALL, MOTORS_NOT_RESPONDING, trigger_combiner=ALL),
        T(FLYING, IS_FLYING, trigger_combiner=ALL)],
    RESET: [T(PRE_FLIGHT_NOT_PASSED)],
    WARNING_LEVEL_OUT: [
        T(EXCEPT_FREE_FALL, WDT_TIMEOUT | IS_TUMBLED | EMERGENCY_STOP | DECK_FAULT,
          trigger_combiner=ANY),
        T(EXCEPT_FREE_FALL, MOTORS_NOT_RESPONDING, trigger_combiner=ALL),
        T(FLYING, NONE, WDT_WARNING | WDT_TIMEOUT, ALL)],
    EXCEPT_FREE_FALL: [T(LOCKED)],
    LOCKED: [T(LOCKED, trigger_combiner=NEVER, blocker_combiner=ALWAYS)],
    CRASHED: [
        T(PRE_FLIGHT_NOT_PASSED, NONE, IS_CRASHED | IS_TUMBLED, ALL),
        T(LOCKED, EMERGENCY_STOP, trigger_combiner=ALL)],
}


def _met(conditions: int, required: int, negated: int, combiner: int) -> bool:
    if combiner == ALL:
        return (~conditions & required) == 0 and (conditions & negated) == 0
    if combiner == ANY:
        return (conditions & required) != 0 or (~conditions & negated) != 0
    return combiner == ALWAYS


def next_state(state: int, conditions: int) -> int:
    for t in TRANSITIONS[state]:
        if _met(conditions, t.triggers, t.negated_triggers, t.trigger_combiner) and not _met(
                conditions, t.blockers, t.negated_blockers, t.blocker_combiner):
            return t.new_state
    return state


class Supervisor:
    def __init__(self, console):
        self.console = console
        self.state = NOT_INITIALIZED
        self.armed = False
        self.crashed = False
        self.tumbled = False
        self.emergency_stop = False
        self.emergency_watchdog_s: float | None = None
        self.param_emergency_stop = 0  # stabilizer.stop
        self.tumble_check_enabled = 1  # supervisor.tmblChckEn
        self._tumble_since: float | None = None
        self._thrust_at: float | None = None
        self._armed_at = self._landed_at = self._arming_since = None
        self.info = 0

    # what the firmware's other modules ask
    @property
    def can_arm(self) -> bool:
        return self.state == PRE_FLIGHT_PASSED

    @property
    def can_fly(self) -> bool:
        return self.state in (READY_TO_FLY, FLYING, WARNING_LEVEL_OUT, LANDED)

    @property
    def is_flying(self) -> bool:
        return self.state in (FLYING, WARNING_LEVEL_OUT)

    @property
    def motors_allowed(self) -> bool:
        return self.state in (ARMING, READY_TO_FLY, FLYING, WARNING_LEVEL_OUT, LANDED)

    def request_arming(self, do_arm: bool) -> bool:
        if do_arm == self.armed:
            return True
        if do_arm and not self.can_arm:
            return False
        self.armed = do_arm
        return True

    def request_crash_recovery(self, recover: bool = True) -> bool:
        if recover and not self.crashed:
            return True
        if recover and self.crashed and not self.tumbled:
            self.crashed = False
            return True
        if not recover:
            self.crashed = True
            return True
        return False

    def update(self, t: float, acc_g, motors_over_idle: bool, setpoint_age_s: float,
               planner_state: int, trajectory_finished: bool) -> None:
        """One supervisor step (the firmware runs it at 25 Hz): conditions, transition, info."""
        c = ARMED if self.armed else 0
        if motors_over_idle:
            self._thrust_at = t
        if self._thrust_at is not None and t - self._thrust_at < IS_FLYING_HYSTERESIS_S:
            c |= IS_FLYING
        if self._tumble_check(t, acc_g) and self.tumble_check_enabled:
            c |= IS_TUMBLED
        if setpoint_age_s > WDT_STABILIZE_S:
            c |= WDT_WARNING
        if setpoint_age_s > WDT_SHUTDOWN_S:
            c |= WDT_TIMEOUT
        if self.emergency_stop or self.param_emergency_stop or (
                self.emergency_watchdog_s is not None and t > self.emergency_watchdog_s + 1.0):
            c |= EMERGENCY_STOP
        if self.crashed:
            c |= IS_CRASHED
        if self.state == READY_TO_FLY and self._armed_at is not None \
                and t - self._armed_at > PREFLIGHT_TIMEOUT_S:
            c |= PREFLIGHT_TIMEOUT
        if self._landed_at is not None and t - self._landed_at > LANDING_TIMEOUT_S:
            c |= LANDING_TIMEOUT
        c |= RPM_AT_ARMING_VALID  # brushed motors: no RPM check
        if self.state == ARMING and self._arming_since is not None \
                and t - self._arming_since > SPINUP_TIMEOUT_S:
            c |= SPINUP_TIMEOUT
        new = next_state(self.state, c)
        if new != self.state:
            previous, self.state = self.state, new
            self._after_transition(previous, t)
        self.tumbled = bool(c & IS_TUMBLED)
        self.info = (self.can_arm << 0 | self.armed << 1 | AUTO_ARMING << 2 | self.can_fly << 3
                     | self.is_flying << 4 | self.tumbled << 5 | (self.state == LOCKED) << 6
                     | self.crashed << 7 | ((planner_state & 1) == 1) << 8
                     | trajectory_finished << 9 | (planner_state == 3) << 10)

    def _tumble_check(self, t: float, acc_g) -> bool:
        ax, ay, az = acc_g
        if abs(ax) < 0.1 and abs(ay) < 0.1 and abs(az) < 0.1:
            self._tumble_since = None  # free fall is a valid flight mode
        if az < TILT_ACC_Z:
            if self._tumble_since is None:
                self._tumble_since = t
            tilted_for = t - self._tumble_since
            return (az < UPSIDE_DOWN_ACC_Z and tilted_for > UPSIDE_DOWN_TIME_S) or tilted_for > TILT_TIME_S
        self._tumble_since = None
        return False

    def _after_transition(self, previous: int, t: float) -> None:
        new = self.state
        self._arming_since = t if new == ARMING else None
        if new == READY_TO_FLY:
            self._armed_at = t
        if new == LANDED:
            self._landed_at = t
        if new == EXCEPT_FREE_FALL:
            self.console("SUP: free falling!\n")
        if new == LOCKED:
            self.console("SUP: Locked, reboot required\n")
        if new == CRASHED:
            self.console("SUP: Crashed, recovery required\n")
            self.request_crash_recovery(False)
        if new not in (ARMING, READY_TO_FLY, FLYING, WARNING_LEVEL_OUT, LANDED):
            self.request_arming(False)
        if AUTO_ARMING and new == PRE_FLIGHT_PASSED:
            self.request_arming(True)

    def override(self, setpoint):
        """The setpoint the controller gets: as given, levelled out, or the null setpoint."""
        from .setpoint import ABS, DISABLE, VELOCITY, Setpoint
        if self.state in (ARMING, READY_TO_FLY, LANDED, FLYING):
            return setpoint
        if self.state == WARNING_LEVEL_OUT:
            sp = setpoint.copy()
            sp.mode.update(x=DISABLE, y=DISABLE, roll=ABS, pitch=ABS, yaw=VELOCITY)
            sp.attitude[0] = sp.attitude[1] = 0.0
            sp.attitude_rate[2] = 0.0
            return sp  # z as it was
        return Setpoint()
