"""The controller core (plain Python, no ROS): the state machine and the 5 kHz tick.

Modes (same PID gains in all three; feedforward.py):
  ``pid``              tau = u_pid                                   (no model while tracking)
  ``pid_ff``           tau = u_pid + tau_ff(p_d, p_dot_d, p_ddot_d)  (the paper: Eqs 4-21 at 1 kHz)
  ``computed_torque``  tau = M(q) (q_ddot_d + M0^-1 u_pid) + h(q, q_dot), M and h on the measured
                       state at 1 kHz, u_pid at 5 kHz; M0 = M at home makes the gains comparable.
States (shared/states.py): IDLE (not commanding; drives disabled), STARTING, HOLD (PID on a frozen
position plus gravity feedforward - never a silent zero torque), TRACKING, STOPPING (a controlled
stop: to rest, then the drives off), FAULT (latched; commands stop until reset).  What the arm
does is supervised in every commanding state (supervision.py); the trajectory constraints are
tolerances.py's; targets are validated by admission.py before anything moves, and the ticks
then only index their pre-sampled arrays and run the PID.  Units: SI, rad.

Every way into motion (enable, reset) re-seeds from the measured state and starts a new epoch;
every way out of it (disable, fault) starts one too.  A target validated in an older epoch is
never started.  HOLD and TRACKING are only entered and kept while the drives report ENABLED with
this controller as the owner of their command stream.  Only this class assigns the state:
stops.py and handover.py decide, the core applies.

Targets: admission.py validates against a snapshot of the reference state (:meth:`snapshot`) and
the tick starts the result (:meth:`install`); a node takes the snapshot on its loop thread,
validates in its I/O thread and hands the Reference over.
"""
from __future__ import annotations

from dataclasses import replace

from ..model.robot import DeltaRobot
from ..shared.states import (FAULT, HOLD, IDLE, STARTING, STOPPING, TRACKING, ControllerState, DriveReport,
                             DriveState, TrajectoryResult)
from .admission import Admission, Reference, ReferenceSnapshot, TrajectoryRejected, sample_index
from .command import JointCommand
from .controller_config import ControllerConfig
from . import handover, retreat
from .path_stop import stop_reference
from .stops import ControlledStops, StopEnd
from .supervision import Supervisor
from .tolerances import Constraints, GoalCheck, MeasuredPlatform


def _with_torque_limit(cfg: ControllerConfig, P) -> ControllerConfig:
    """torque_limit None: the drives' own limit."""
    return cfg if cfg.torque_limit is not None else replace(cfg, torque_limit=P.drive_torque_limit)


class ControllerCore:
    """Call :meth:`tick` at the PID rate with the latest feedback; it returns the torque command
    (N m, 3) or None when the controller must not command (IDLE, FAULT)."""

    def __init__(self, robot: DeltaRobot, cfg: ControllerConfig):
        cfg = _with_torque_limit(cfg, robot.params)
        self.robot, self.cfg, self.fast, self.P = robot, cfg, robot.fast, robot.params
        self.admission = Admission(robot, cfg)
        self.command = JointCommand(robot, cfg)      # the torque each tick, what was last commanded
        self.supervisor = Supervisor(self.P.joint_names)
        self.constraints = Constraints(self.P.joint_names)
        self.platform = MeasuredPlatform(robot.fast)
        self.state, self.reason = IDLE, "waiting for enable"
        self.ref = self._retreat = None         # the reference played; a retreat move waiting for the drives
        self.ticks, self.rejected, self.accepted = 0, 0, 0
        self.events: list[str] = []        # human-readable log lines for the shell to print
        self.epoch = 0                     # +1 at every enable, reset, disable and fault
        self.drives = DriveReport()
        self.result, self.result_tag = None, None   # the last trajectory's TrajectoryResult (None while it runs), its tag
        self.wants_drives_off = False       # the shell asks the drives for torque off + brakes while this is set
        self.stopper = ControlledStops()
        self._hold_unusable, self._hold_reason = "", "enabled: holding the measured position"
        self._starting_since = self._last_cmd_t = 0.0   # s; the newest command's time (its feedback's stamp)

    # ------------------------------------------------------------ states
    def event(self, msg: str) -> None:
        self.events.append(msg)

    def new_epoch(self, keep_ref: bool = False) -> None:
        self.epoch += 1
        if not keep_ref:
            self.ref = None
        self._retreat = None
        self.constraints.goal = None

    def set_drives(self, report: DriveReport) -> None:
        """The drives' newest report (call on the tick's thread); checked on every tick.  A drive
        fault reported after the controller's own FAULT joins its reason (the latch says both)."""
        if (self.state == FAULT and report.state == DriveState.FAULT and self.drives.state != DriveState.FAULT
                and "drives fault" not in self.reason):
            self.reason = f"{self.reason}; then {report.describe()}"
            self.event(f"FAULT: {self.reason}")
        self.drives = report

    def enable(self, now: float, q, v, after_reset: bool = False) -> tuple[bool, str]:
        """IDLE -> HOLD at the measured position, bumpless (gravity feedforward, PID at rest).
        Until the drives report ENABLED and ours the controller is STARTING: it commands the
        hold torque (the drives keep their brakes on until they are enabled) but says HOLD only
        once the drives confirm; without confirmation within drive_enable_timeout -> FAULT."""
        if self.state == FAULT:
            return False, f"in FAULT ({self.reason}): reset first"
        if self.state in (HOLD, TRACKING):
            return True, f"already {self.state}"
        d = self.drives
        if d.state == DriveState.FAULT:
            return False, f"{d.describe()}: reset first"
        if d.state == DriveState.ENABLED and not d.owned:
            return False, f"{d.describe()}: another controller owns the drives"
        self.new_epoch()
        self.hold_at(q, v, now)
        self.wants_drives_off = False
        self._last_cmd_t = now
        self._hold_reason = ("fault reset: holding the measured position" if after_reset
                             else "enabled: holding the measured position")
        self.state, self._starting_since = STARTING, now
        self.reason = "waiting for the drives to report enabled"
        if self.drives.ready_since(now):         # (a report from before the enable confirms nothing)
            self._confirmed(now)
        else:
            self.event(f"{STARTING}: {self.reason}")
        return True, self.reason

    def _confirmed(self, now: float) -> None:
        self.state, self.reason = HOLD, self._hold_reason
        if self._retreat is not None:
            ref, self._retreat = self._retreat, None
            self.reason = (f"enabled at a point outside the usable workspace; retreating "
                           f"{1e3 * ref.retreat_distance:.1f} mm to a usable point")
            self.event(self.reason)
            self._take(ref, now)
            return
        if self._hold_unusable:
            self.reason = f"{self.reason} (outside the usable workspace: {self._hold_unusable})"
        self.event(self.reason)

    def _out_of_motion(self, state: ControllerState, reason: str, line: str | None = None) -> None:
        """Every way out of motion: a new epoch, the drives asked off, `state` because of `reason`."""
        self.new_epoch()
        self.state, self.reason, self.wants_drives_off = state, reason, True
        self.event(f"{state}: {reason}" if line is None else line)

    def disable(self) -> tuple[bool, str]:
        """IDLE now (use request_stop while the arm may move: this one does not stop it)."""
        self._out_of_motion(IDLE, "disabled by request", "disabled by request")
        return True, self.reason

    def fault(self, reason: str) -> None:
        """Category 0: commands stop now and the drives are asked off (their quick stop acts).
        For lost or untrusted feedback and faults of the drives; a violation whose feedback is
        still good stops under control first (request_stop(..., FAULT))."""
        if self.state != FAULT:
            self._out_of_motion(FAULT, reason)

    def clear_fault(self) -> tuple[bool, str]:
        """FAULT -> IDLE (the shell then enables again, which re-seeds from the measured state)."""
        if self.state != FAULT:
            return True, f"no fault to clear (state {self.state})"
        self.new_epoch()
        self.state, self.reason = IDLE, "fault cleared"
        self.event(self.reason)
        return True, self.reason

    # ------------------------------------------------------------ controlled stops (stops.py)
    def request_stop(self, now: float, q, v, why: str, then: ControllerState = IDLE) -> tuple[bool, str]:
        """Bring the arm to rest under control, then the drives off, then `then` (IDLE for a
        deactivate or an exit, FAULT for a fault): a trajectory stops on its path, a held arm
        ramps its measured speed to zero.  Returns (ok, message)."""
        st = self.state
        if st in (IDLE, FAULT):
            return True, f"not commanding ({st})"
        if st == STARTING:                       # nothing moves yet: the brakes are still on
            self._out_of_motion(then, why)
            return True, why
        if st == STOPPING:
            return True, self.stopper.escalate(then, why, self.reason)
        self.wants_drives_off = False
        if st == TRACKING and self.ref is not None:
            if not self.ref.stop_reason:         # on its path; an aborted one is already stopping on it
                self.abort(sample_index(self.ref.t0, now, self.cfg.update_rate, self.ref.n), now, why, count=False)
            self.constraints.goal = None
        else:
            self.new_epoch(keep_ref=True)        # targets validated before the stop are dropped
            self.ref = self.stopper.ramp(now, q, v, why, self.admission.joint_acceleration_limits(),
                                         self.cfg.update_rate, self.epoch)
            self.command.feedforward.restart()
        self.state = STOPPING
        self.reason = self.stopper.begin(then, why, now, (self.ref.n - 1) * self.cfg.dt)
        self.event(f"{STOPPING}: {self.reason}")
        return True, self.reason

    def _stop_over(self, now: float, end) -> None:
        """A controlled stop is over (its drives are off) or cut (stops.StopEnd): IDLE or FAULT."""
        self._out_of_motion(*self.stopper.ending(now, end, self.drives))

    # ------------------------------------------------------------ holding
    def _hold_still(self, q) -> None:
        """Freeze the reference at q (rad) with its gravity torque as feedforward: HOLD."""
        self.command.hold_still(q)
        self.ref, self.state = None, HOLD

    def hold_at(self, q, v, now: float) -> None:
        """Enter HOLD at a measured position, bumpless (PID filter seeded with the measured rate,
        integral empty).  A point outside the usable workspace gets a retreat move, started once
        the drives confirm."""
        self._hold_still(q)
        self.command.pid.reset(v_meas=v)
        self._hold_unusable, self._retreat, note = retreat.holding_point(self.admission, self.snapshot(),
                                                                             self.command.hold_q, now)
        if note:
            self.event(note)

    def _hold_tick(self, q, v, now: float):
        self._last_cmd_t = now
        return self.command.holding(q, v, self.cfg.torque_limit)

    # ------------------------------------------------------------ live changes (loop thread, between ticks)
    def set_robot(self, robot: DeltaRobot) -> None:
        """A new model (robot.payload changed; the caller refuses it while TRACKING).  In HOLD the
        gravity feedforward becomes the new model's at once: the torque steps by what the new
        payload itself means, and the PID integral that carried the mismatch unwinds."""
        self.robot, self.fast, self.P = robot, robot.fast, robot.params
        self.admission = Admission(robot, self.cfg)
        self.command.set_robot(robot, holding=self.state in (HOLD, STARTING))
        self.platform = MeasuredPlatform(robot.fast)

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """Live parameters: new gains bumplessly (JointPID), new limits and tolerances for the
        next target and the next check, a new mode from the next tick (the caller refuses that
        while TRACKING).  The rates cannot change."""
        if (cfg.update_rate, cfg.dynamics_rate) != (self.cfg.update_rate, self.cfg.dynamics_rate):
            raise ValueError("update_rate / dynamics_rate cannot change at run time")
        cfg = _with_torque_limit(cfg, self.P)
        if cfg.gains != self.cfg.gains:
            self.command.pid.set_gains(tuple(cfg.gains))
        self.cfg = cfg
        self.admission = Admission(self.robot, cfg)

    # ------------------------------------------------------------ trajectories
    def snapshot(self) -> ReferenceSnapshot:
        """The reference state admission needs, at this instant (call it on the loop thread)."""
        ref = self.ref if self.state in (TRACKING, STOPPING) else None
        hq = self.command.hold_q
        return ReferenceSnapshot(self.state, self.epoch, hq, tuple(self.command.last_des), ref,
                                 ref.t0 if ref is not None else 0.0)

    def admit(self, check, snap: ReferenceSnapshot | None, *args) -> Reference:
        """One of admission's checks (cartesian, joint, goal: check(snap, *args)) against `snap`
        (None: a snapshot now, single-threaded use); raises TrajectoryRejected (counted)."""
        try:
            return check(snap or self.snapshot(), *args)
        except TrajectoryRejected:
            self.rejected += 1
            raise

    def install(self, ref: Reference, now: float):
        """Start a prepared reference (loop thread): (ok, message); handover.py has the rules."""
        t, note = handover.start_time(ref, now, self.cfg.dt, self.state == TRACKING)
        return self._take(ref, t, note)

    def _take(self, ref: Reference, t: float | None, note: str = ""):
        """TRACKING `ref` from controller time t if handover allows it (t None: refused, `note` says why)."""
        why = note if t is None else handover.refusal(ref, self.epoch, self.state, self.reason, self.ref,
                                                      self.command.hold_q, t, self.cfg.update_rate)
        if why:
            self.rejected += 1
            self.event(why)
            return False, why
        preempt = self.state == TRACKING
        self.constraints.goal = None             # a new target ends the previous one's goal check
        self.result, self.result_tag = None, ref.tag     # its result, once it is over
        ref.t0, self.ref, self.state = t, ref, TRACKING
        self.command.feedforward.restart()
        self.accepted += 1
        self.reason = handover.started(ref, preempt, self.cfg.dt)
        self.event(self.reason)
        if note:
            self.event(note)
        return True, self.reason

    def cancel(self, now: float, why: str) -> tuple[bool, str]:
        """The running trajectory stops on its path, then HOLD (CANCELED); the drives stay on."""
        ref = self.ref
        if self.state != TRACKING or ref is None:
            return False, f"nothing to cancel ({self.state})"
        if not ref.stop_reason:
            k = sample_index(ref.t0, now, self.cfg.update_rate, ref.n)
            self.abort(k, now, why, count=False, result=TrajectoryResult.CANCELED)
        return True, self.reason

    # ------------------------------------------------------------ the 5 kHz tick
    def tick(self, now: float, q, v, fb_time: float):
        """One PID tick at controller time `now` (s) with feedback (q rad, v rad/s) stamped
        `fb_time` (s, same clock).  Returns the torque command (3-tuple, N m) or None."""
        st, c = self.state, self.cfg
        if st == IDLE or st == FAULT:
            return None
        if now - fb_time > c.feedback_timeout:
            self.fault(f"stale feedback: newest joint feedback is {1e3 * (now - fb_time):.1f} ms old "
                       f"(limit {1e3 * c.feedback_timeout:.1f} ms); commands stopped")
            return None
        if st == STOPPING:
            end = self.stopper.over(now, self.drives, self.wants_drives_off)
            if end is not None:
                self._stop_over(now, end)
                return None
        slot = int(now * c.dynamics_rate + 1e-6)          # the 1 kHz slot, by time (sim time)
        playing = self.ref if st in (TRACKING, STOPPING) else None
        cmd = self.command
        why = self.supervisor.check(c.supervision, c.update_rate, slot, now, q, v, playing, (cmd.hold_q, cmd.hold_p),
                                    st == STOPPING, None if st == STARTING else now - self._last_cmd_t,
                                    self.platform.distance)
        if why:
            if st == STOPPING:
                self._stop_over(now, StopEnd(f"{why} during the stop", True))
                return None
            if st == STARTING:
                self.fault(f"{why} before the drives were enabled")
                return None
            if not self.drives.ready:
                self.fault(f"{self.drives.describe()} while the controller was {st}; commands stopped")
                return None
            self.ref = None                  # the arm is off its reference: ramp from where it is
            self.state = st = HOLD
            self.request_stop(now, q, v, why, FAULT)
            self.event(f"FAULT pending: {why}")
            st = STOPPING
        if st == STARTING:
            if self.drives.ready_since(self._starting_since):
                self._confirmed(now)
                st = self.state
            elif now - self._starting_since > c.drive_enable_timeout:
                self.fault(f"{self.drives.describe()}: not enabled for this controller within "
                           f"{c.drive_enable_timeout:g} s of enable")
                return None
            else:
                self.command.pid.reset(v_meas=v)   # nothing moves yet: the integral stays empty
                return self._hold_tick(q, v, now)
        elif st != STOPPING and not self.drives.ready:
            self.fault(f"{self.drives.describe()} while the controller was {st}; commands stopped")
            return None
        self.ticks += 1
        ref = self.ref
        if not (st == TRACKING or (st == STOPPING and ref is not None)):
            self._held(now, q, v, st, slot)
            return self._hold_tick(q, v, now)
        k = sample_index(ref.t0, now, c.update_rate)
        if k >= ref.n:
            if st == STOPPING:               # the stop's reference has ended: hold until at rest
                self._hold_still(ref.q[-1])
                self.state = STOPPING
                self.stopper.reference_ended(now)
            else:
                self._finished(ref, now)
            return self._hold_tick(q, v, now)
        k = max(k, 0)
        qr, vr = ref.q[k].tolist(), ref.qd[k].tolist()
        if not ref.stop_reason:
            why = self.constraints.path_violation(c, ref, k, q, v, qr, vr, now, slot, self.platform.distance)
            if why:
                self.abort(k, now, why)
                ref, k = self.ref, 0                # the stop's first sample is this one
        self._last_cmd_t = now
        return self.command.tracking(c, ref, k, qr, vr, q, v, slot)

    def _held(self, now: float, q, v, st, slot: int) -> None:
        """HOLD (or a stop at rest): the drives off once at rest, the goal check after a trajectory."""
        if st == STOPPING and not self.wants_drives_off:
            msg = self.stopper.at_rest(now, v)
            if msg:                              # at rest: the drives off (still holding)
                self.wants_drives_off, self.reason = True, msg
                self.event(f"{STOPPING}: {msg}")
        done = self.constraints.check_goal(self.cfg, now, q, v, self.command.hold_q, slot, self.platform.distance)
        if done is not None:
            self.result, self.reason = done
            self.event(self.reason)

    def abort(self, k: int, now: float, why: str, count: bool = True,
              result: TrajectoryResult = TrajectoryResult.PATH_TOLERANCE_VIOLATED) -> None:
        """Stop the reference on its path from sample k (path_stop.py), then HOLD with `result`."""
        r = self.ref
        self.ref = stop_reference(r, k, now, self.cfg, self.admission.joint_acceleration_limits(), self.epoch, why)
        self.ref.stop_result = result
        self.command.feedforward.restart()
        self.constraints.aborted += count
        self.reason = (f"aborted {r.label} at t={k * self.cfg.dt:.4f} s: {why}; stopping on the path in "
                       f"{(self.ref.n - 1) * self.cfg.dt:.3f} s")
        self.event(self.reason)

    def _finished(self, ref: Reference, now: float) -> None:
        self._hold_still(ref.q[-1])         # the PID keeps its state: bumpless
        if ref.stop_reason:
            self.reason = f"stopped on the path after an abort ({ref.stop_reason}): holding"
            self.result = TrajectoryResult(ref.stop_result)
        else:
            self.reason = "trajectory finished: holding its last point"
            self.constraints.goal = GoalCheck(now, ref.label, None if ref.p is None else tuple(ref.p[-1].tolist()),
                                              tolerances=ref.tolerances)
        self.event(self.reason)
