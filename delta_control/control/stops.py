"""Controlled stops (IEC 60204-1 stop category 1) of the controller core: the arm brought to rest
under control, then the drives asked off, then IDLE or FAULT (supervision.py says how a stop
moves and what bounds it).  This is the stop's own bookkeeping (its plan) and its decisions:
when it is over, what it ends in, when the arm is at rest.  ControllerCore alone applies them
to its state."""
from __future__ import annotations

from dataclasses import dataclass

from ..shared.states import FAULT, ControllerState, DriveReport, DriveState
from .admission import Reference
from .supervision import DRIVES_OFF_WAIT, REST_SPEED, STOP_DECELERATION_SHARE, STOP_SETTLE, ramp_to_rest


@dataclass
class StopPlan:
    then: ControllerState                # IDLE (deactivate, exit) or FAULT (a violation)
    why: str
    t0: float                            # s, controller time the stop began
    deadline: float                      # s, by when it must have ended (else the torque is cut)
    settle_end: float | None = None      # s, the settle's end once the stop's reference has ended


@dataclass(frozen=True)
class StopEnd:
    """A stop is over: its drives are off (cut False) or the torque must be cut (cut True)."""
    what: str
    cut: bool


class ControlledStops:
    def __init__(self):
        self.plan: StopPlan | None = None
        self.count = 0                   # controlled stops made

    def ramp(self, now: float, q, v, why: str, accel_limits, rate: float, epoch: int) -> Reference:
        """A held arm's stop: every joint from its measured state to rest on a ramp at a share of
        the joint acceleration limits."""
        Q, QD, QDD = ramp_to_rest(q, v, STOP_DECELERATION_SHARE * accel_limits, rate)
        return Reference(now, Q, QD, QDD, label="controlled stop", after_tracking=True, epoch=epoch, stop_reason=why)

    def begin(self, then: ControllerState, why: str, now: float, duration: float) -> str:
        """A stop whose reference lasts `duration` s has begun: its plan and bound; the reason."""
        self.count += 1
        self.plan = StopPlan(then, why, now, now + duration + STOP_SETTLE + DRIVES_OFF_WAIT)
        return (f"{why}: controlled stop, at rest in {duration:.3f} s, then the drives off"
                + (" (FAULT)" if then == FAULT else ""))

    def escalate(self, then: ControllerState, why: str, reason: str) -> str:
        """A stop requested while one runs: it ends in FAULT if either asks for it."""
        if then == FAULT and self.plan.then != FAULT:
            self.plan.then, self.plan.why = FAULT, why
        return f"already stopping ({reason})"

    def over(self, now: float, drives: DriveReport, drives_off_asked: bool) -> StopEnd | None:
        """Each tick while STOPPING, first: has the stop ended (the drives are off) or must it be
        cut (the drives dropped out, or it outlasted its bound)?  None: it goes on."""
        plan = self.plan
        if drives_off_asked and drives.state != DriveState.ENABLED:
            return StopEnd(drives.describe(), False)
        if not drives.ready:
            return StopEnd(f"{drives.describe()} during the stop", True)
        if now > plan.deadline:
            return StopEnd(f"the stop did not end within {plan.deadline - plan.t0:.3f} s", True)
        return None

    def ending(self, now: float, end: StopEnd, drives: DriveReport) -> tuple[ControllerState, str]:
        """What a stop that is over ends in (IDLE or FAULT, as requested; FAULT when cut or the
        drives fault), and why."""
        plan = self.plan
        then = FAULT if end.cut or drives.state == DriveState.FAULT else plan.then
        tail = (f"torque cut after {now - plan.t0:.3f} s: {end.what}" if end.cut
                else f"stopped in {now - plan.t0:.3f} s, {end.what}")
        if drives.state == DriveState.FAULT and "drives fault" not in tail:
            tail += f"; {drives.describe()}"
        return then, f"{plan.why}; {tail}"

    def reference_ended(self, now: float) -> None:
        """The stop's reference has ended: the core holds there; at rest within STOP_SETTLE."""
        self.plan.settle_end = now + STOP_SETTLE

    def at_rest(self, now: float, v) -> str:
        """Holding at the stop's end: once at rest (or the settle is over), the reason to ask for
        the drives off (still holding); '' not yet."""
        plan = self.plan
        if now >= plan.settle_end or max(abs(v[0]), abs(v[1]), abs(v[2])) < REST_SPEED:
            return f"{plan.why}: at rest after {now - plan.t0:.3f} s, drives off"
        return ""

