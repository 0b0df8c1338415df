"""Controlled stops (IEC 60204-1 stop category 1) of the controller core: the arm brought to rest
under control, then the drives asked off, then IDLE or FAULT (supervision.py says how a stop
moves and what bounds it).  The core owns the states; this is the stop's own bookkeeping and
the transitions it makes on the core."""
from __future__ import annotations

from dataclasses import dataclass

from ..shared.states import FAULT, IDLE, STARTING, STOPPING, TRACKING, ControllerState, DriveState
from .admission import Reference, sample_index
from .supervision import DRIVES_OFF_WAIT, REST_SPEED, STOP_DECELERATION_SHARE, STOP_SETTLE, ramp_to_rest


@dataclass
class StopPlan:
    then: ControllerState                # IDLE (deactivate, exit) or FAULT (a violation)
    why: str
    t0: float                            # s, controller time the stop began
    deadline: float                      # s, by when it must have ended (else the torque is cut)
    settle_end: float | None = None      # s, the settle's end once the stop's reference has ended


class ControlledStops:
    def __init__(self):
        self.plan: StopPlan | None = None
        self.count = 0                   # controlled stops made

    def request(self, core, now: float, q, v, why: str, then: ControllerState = IDLE) -> tuple[bool, str]:
        """Begin a stop: a running trajectory stops on its path, a held arm ramps its measured
        speed to zero.  Returns (ok, message)."""
        st = core.state
        if st in (IDLE, FAULT):
            return True, f"not commanding ({st})"
        if st == STARTING:                   # nothing moves yet: the brakes are still on
            core.new_epoch()
            core.state, core.reason, core.wants_drives_off = then, why, True
            core.event(f"{then}: {why}")
            return True, core.reason
        if st == STOPPING:
            if then == FAULT and self.plan.then != FAULT:
                self.plan.then, self.plan.why = FAULT, why
            return True, f"already stopping ({core.reason})"
        self.count += 1
        core.wants_drives_off = False
        ref = core.ref
        if st == TRACKING and ref is not None:
            if not ref.stop_reason:          # on its path; an aborted one is already stopping on it
                k = sample_index(ref.t0, now, core.cfg.update_rate, ref.n)
                core.abort(k, now, why, count=False)
            core.constraints.goal = None
        else:                                # every joint from its measured state to rest on a ramp
            a = STOP_DECELERATION_SHARE * core.admission.joint_acceleration_limits()
            Q, QD, QDD = ramp_to_rest(q, v, a, core.cfg.update_rate)
            core.new_epoch(keep_ref=True)    # targets validated before the stop are dropped
            core.ref = Reference(now, Q, QD, QDD, label="controlled stop", after_tracking=True, epoch=core.epoch,
                                 stop_reason=why)
            core.feedforward.restart()
        core.state = STOPPING
        dur = (core.ref.n - 1) * core.cfg.dt
        self.plan = StopPlan(then, why, now, now + dur + STOP_SETTLE + DRIVES_OFF_WAIT)
        core.reason = (f"{why}: controlled stop, at rest in {dur:.3f} s, then the drives off"
                       + (" (FAULT)" if then == FAULT else ""))
        core.event(f"{STOPPING}: {core.reason}")
        return True, core.reason

    def over(self, core, now: float) -> bool:
        """Each tick while STOPPING, first: has the stop ended (the drives are off) or must it be
        cut (the drives dropped out, or it outlasted its bound)?  True: it is over, no command."""
        d, plan = core.drives, self.plan
        if core.wants_drives_off and d.state != DriveState.ENABLED:
            self.end(core, now, f"{d.describe()}")
        elif not d.ready:
            self.end(core, now, f"{d.describe()} during the stop", cut=True)
        elif now > plan.deadline:
            self.end(core, now, f"the stop did not end within {plan.deadline - plan.t0:.3f} s", cut=True)
        else:
            return False
        return True

    def end(self, core, now: float, what: str, cut: bool = False) -> None:
        """The stop is over (the drives are off) or cut: IDLE or FAULT, as requested."""
        plan = self.plan
        then = FAULT if cut or core.drives.state == DriveState.FAULT else plan.then
        core.new_epoch()
        core.wants_drives_off = True
        tail = f"torque cut after {now - plan.t0:.3f} s: {what}" if cut else f"stopped in {now - plan.t0:.3f} s, {what}"
        if core.drives.state == DriveState.FAULT and "drives fault" not in tail:
            tail += f"; {core.drives.describe()}"
        core.state, core.reason = then, f"{plan.why}; {tail}"
        core.event(f"{then}: {core.reason}")

    def reference_ended(self, now: float) -> None:
        """The stop's reference has ended: the core holds there; at rest within STOP_SETTLE."""
        self.plan.settle_end = now + STOP_SETTLE

    def holding(self, core, now: float, v) -> None:
        """Holding at the stop's end: once at rest, ask for the drives off (still holding)."""
        plan = self.plan
        if not core.wants_drives_off and (now >= plan.settle_end or max(abs(v[0]), abs(v[1]), abs(v[2])) < REST_SPEED):
            core.wants_drives_off = True
            core.reason = f"{plan.why}: at rest after {now - plan.t0:.3f} s, drives off"
            core.event(f"{STOPPING}: {core.reason}")
