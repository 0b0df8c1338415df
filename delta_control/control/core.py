"""The controller core (plain Python, no ROS): 5 kHz PID + 1 kHz dynamics, states, trajectories.

Modes (same PID gains in all three):
  ``pid``              tau = u_pid                                   (no model while tracking)
  ``pid_ff``           tau = u_pid + tau_ff(p_d, p_dot_d, p_ddot_d)  (the paper: Eqs 4-21 at 1 kHz)
  ``computed_torque``  tau = M(q) (q_ddot_d + M0^-1 u_pid) + h(q, q_dot), M and h on the measured
                       state at 1 kHz, u_pid at 5 kHz; M0 = M at home makes the gains comparable.
States: IDLE (not commanding; drives disabled), STARTING, HOLD (PID on a frozen position plus
gravity feedforward - never a silent zero torque), TRACKING, STOPPING (a controlled stop: to rest,
then the drives off), FAULT (latched; commands stop until reset).  What the arm does is
supervised in every commanding state (supervision.py).

Trajectories are validated in full before anything moves (finite, increasing times, workspace
and singularity margins, joint speed/acceleration limits, predicted torque from one batch
inverse-dynamics call, a start that matches the current reference) and sampled once at the
PID rate; the ticks then only index arrays and run the PID.  Units: SI, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from ..model import dynamics as dyn
from ..model import kinematics as kin
from ..model.kinematics import REASONS, WorkspaceError
from ..model.robot import DeltaRobot
from .controller_params import DEFAULTS as D
from .controller_params import MODES, gain_defaults
from ..shared.states import (FAULT, HOLD, IDLE, STARTING, STOPPING, TRACKING, ControllerState, DriveReport,
                             DriveState, TrajectoryResult)
from .admission import Admission, Reference, ReferenceSnapshot, TrajectoryRejected
from .path_stop import stop_on_path
from .pid import JointPID, PidGains
from .supervision import (DRIVES_OFF_WAIT, REST_SPEED, STOP_DECELERATION_SHARE, STOP_SETTLE, STOP_WINDOW_FACTOR,
                          SupervisionLimits, ramp_to_rest)
from .trajectory import SampledTrajectory, hermite_sample, ruckig_move


class ControlMode(StrEnum):
    """What the controller commands: PID alone, PID + the 1 kHz dynamics feedforward (the
    paper's scheme), or computed torque (the model's M and h around the PID)."""
    PID = "pid"
    PID_FF = "pid_ff"
    COMPUTED_TORQUE = "computed_torque"




@dataclass(frozen=True)
class ControllerConfig:
    # defaults: the controller's parameter table (controller_params.py), the one source
    mode: ControlMode = ControlMode(D["mode"])
    update_rate: int = D["update_rate"]                     # Hz, PID
    dynamics_rate: int = D["dynamics_rate"]                 # Hz, feedforward / M, h
    gains: tuple = (PidGains(**gain_defaults()),) * 3
    torque_limit: float | None = None                       # N m, clamp on the total command; None = the drives' (robot.*)
    torque_margin: float = D["torque_margin"]               # predicted |tau_ff| must stay below margin * torque_limit
    feedback_timeout: float = D["feedback_timeout"]         # s without new feedback -> FAULT
    start_tolerance: float = D["start_tolerance"]           # m, trajectory start vs current reference position
    velocity_tolerance: float = D["velocity_tolerance"]     # m/s, trajectory start vs current reference velocity
    auto_approach: bool = D["auto_approach"]                # from HOLD: prepend a jerk-limited move to a far start
    max_cartesian_velocity: float = D["max_cartesian_velocity"]          # m/s
    max_cartesian_acceleration: float = D["max_cartesian_acceleration"]  # m/s^2
    approach_velocity: float = D["goal.max_velocity"]       # m/s, ~/goal and approach moves
    approach_acceleration: float = D["goal.max_acceleration"]  # m/s^2
    approach_jerk: float = D["goal.max_jerk"]               # m/s^3
    max_duration: float = D["max_duration"]                 # s, longest trajectory accepted (memory: 5 kHz samples)
    # execution constraints (joint_trajectory_controller's constraints.*; 0 = not checked)
    stopped_velocity_tolerance: float = D["constraints.stopped_velocity_tolerance"]  # rad/s (m/s for a Cartesian end)
    goal_time: float = D["constraints.goal_time"]           # s after the end to reach the goal tolerances (0 = no limit)
    joint_trajectory_tolerance: tuple = (D["constraints.{joint}.trajectory"],) * 3   # rad, |q_ref - q| while tracking
    joint_goal_tolerance: tuple = (D["constraints.{joint}.goal"],) * 3               # rad, at the end
    cartesian_trajectory_tolerance: float = D["constraints.cartesian.trajectory"]    # m, platform vs path
    cartesian_goal_tolerance: float = D["constraints.cartesian.goal"]                # m, at the end
    allow_nonzero_velocity_at_trajectory_end: bool = D["allow_nonzero_velocity_at_trajectory_end"]
    drive_enable_timeout: float = D["drive_enable_timeout"]  # s (controller time) for the drives to report enabled
    retreat_margin: float = 0.010         # m past the first usable point when retreating into the workspace (internal)
    ff_interpolation: bool = D["ff_interpolation"]          # pid_ff: interpolate tau_ff between 1 kHz updates
    # per-joint limits (ros2_control joint_limits.<joint>.*); None = the robot parameters' values
    max_joint_velocity: tuple | None = None       # rad/s
    max_joint_acceleration: tuple | None = None   # rad/s^2
    max_joint_effort: tuple | None = None         # N m
    supervision: SupervisionLimits = SupervisionLimits()   # what the arm may do in every commanding state

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode: one of {MODES}, got {self.mode!r}")
        object.__setattr__(self, "mode", ControlMode(self.mode))     # a str from a parameter file
        if not (isinstance(self.update_rate, int) and isinstance(self.dynamics_rate, int)
                and self.update_rate > 0 and self.dynamics_rate > 0):
            raise ValueError(f"update_rate/dynamics_rate: positive integers (Hz), got "
                             f"{self.update_rate!r}/{self.dynamics_rate!r}")
        if self.update_rate % self.dynamics_rate:
            raise ValueError(f"dynamics_rate {self.dynamics_rate} Hz must divide update_rate {self.update_rate} Hz")
        if self.torque_limit is not None and not (math.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"torque_limit: must be finite and > 0, got {self.torque_limit}")
        for k in ("feedback_timeout", "start_tolerance", "velocity_tolerance",
                  "max_cartesian_velocity", "max_cartesian_acceleration", "approach_velocity",
                  "approach_acceleration", "approach_jerk", "max_duration", "stopped_velocity_tolerance",
                  "drive_enable_timeout", "retreat_margin"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be finite and > 0, got {v}")
        for k in ("goal_time", "cartesian_trajectory_tolerance", "cartesian_goal_tolerance"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k}: must be finite and >= 0, got {v}")
        for k in ("joint_trajectory_tolerance", "joint_goal_tolerance"):
            v = getattr(self, k)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ValueError(f"{k}: 3 finite values >= 0 (rad), got {v}")
        if not 0 < self.torque_margin <= 1:
            raise ValueError(f"torque_margin: in (0, 1], got {self.torque_margin}")
        if len(self.gains) != 3:
            raise ValueError("gains: need one set per joint (3)")

    @property
    def dt(self) -> float:
        return 1.0 / self.update_rate

    @property
    def decimation(self) -> int:
        return self.update_rate // self.dynamics_rate


@dataclass
class GoalCheck:
    """After a trajectory's end: is its last point reached (JTC's goal tolerances and
    stopped_velocity_tolerance), and within goal_time?  Checked at dynamics_rate in HOLD."""
    t_end: float                        # s, controller time of the trajectory's end
    label: str
    p_goal: tuple | None = None         # m, a Cartesian trajectory's last point
    q_prev: tuple | None = None         # the measured position at the previous check (speed over 1 ms)
    t_prev: float = 0.0


class ControllerCore:
    """Call :meth:`tick` at the PID rate with the latest feedback; it returns the torque command
    (N m, 3) or None when the controller must not command (IDLE, FAULT)."""

    def __init__(self, robot: DeltaRobot, cfg: ControllerConfig):
        if cfg.torque_limit is None:
            cfg = replace(cfg, torque_limit=robot.params.drive_torque_limit)
        self.robot, self.cfg = robot, cfg
        self.admission = Admission(robot, cfg)
        self.fast = robot.fast
        self.P = robot.params
        self.pid = JointPID(cfg.gains, cfg.dt)
        self.state = IDLE
        self.reason = "waiting for enable"
        self.ref: Reference | None = None
        self.hold_q = None
        self.hold_tau = (0.0, 0.0, 0.0)
        self.ticks = 0
        self.ff = (0.0, 0.0, 0.0)          # feedforward held / interpolated between 1 kHz updates
        self._ff_next = (0.0, 0.0, 0.0)     # feedforward at reference index _ff_next_k (look-ahead)
        self._ff_next_k = -1
        self._Mh = None                    # computed torque: (M, h) from the last 1 kHz update
        self._mh_slot = -1
        self._ff_k = -10 ** 9              # reference index of the last feedforward update
        home = np.array(self.P.home)
        M0, _ = robot.joint_space(robot.inverse_kinematics(home), np.zeros(3))
        self.M0_diag = tuple(float(M0[i, i]) for i in range(3))
        self.last_tau = (0.0, 0.0, 0.0)
        self.last_u = (0.0, 0.0, 0.0)
        self.last_des = (None, None)
        self.events: list[str] = []        # human-readable log lines for the shell to print
        self.rejected = 0
        self.accepted = 0
        self.did_ff = False
        self.epoch = 0                     # +1 at every enable, reset, disable and fault
        self.drives = DriveReport()
        self._starting_since = 0.0
        self._retreat: Reference | None = None
        self._hold_unusable = ""
        self._hold_reason = "enabled: holding the measured position"
        self._goal: GoalCheck | None = None
        self._check_slot = -1               # the 1 kHz slot of the last Cartesian / goal check
        self.aborted = 0                    # trajectories aborted by a path tolerance
        self.goals_reached = 0
        self.goals_missed = 0
        self.result: TrajectoryResult | None = None     # the last trajectory's, None while one runs
        # supervision and controlled stops
        self.wants_drives_off = False       # the shell asks the drives for torque off + brakes while this is set
        self._last_cmd_t = 0.0              # controller time of the newest command (its feedback's stamp)
        self._sup_slot = -1                 # the 1 kHz slot of the last Cartesian following-error check
        self.hold_p = None                  # m, FK of the held position (None: FK has no solution there)
        self._stop_then: ControllerState | None = None
        self._stop_why = ""
        self._stop_t0 = 0.0
        self._stop_deadline = 0.0
        self._settle_end = None             # STOPPING at rest: the settle's end (None while the ramp runs)
        self.stops = 0                      # controlled stops made

    # ------------------------------------------------------------ states
    # Every way into motion (enable, reset) re-seeds from the measured state and starts a new
    # epoch; every way out of it (disable, fault) starts one too.  A target validated in an
    # older epoch is never started.  HOLD and TRACKING are only entered and kept while the
    # drives report ENABLED with this controller as the owner of their command stream.
    def _event(self, msg: str) -> None:
        self.events.append(msg)

    def _new_epoch(self) -> None:
        self.epoch += 1
        self.ref = None
        self._retreat = None
        self._goal = None

    def set_drives(self, report: DriveReport) -> None:
        """The drives' newest report (call on the tick's thread); checked on every tick.  A drive
        fault reported after the controller's own FAULT joins its reason (the latch says both)."""
        if (self.state == FAULT and report.state == DriveState.FAULT and self.drives.state != DriveState.FAULT
                and "drives fault" not in self.reason):
            self.reason = f"{self.reason}; then {report.describe()}"
            self._event(f"FAULT: {self.reason}")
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
        self._new_epoch()
        self.hold_at(q, v, now)
        self.wants_drives_off = False
        self._last_cmd_t = now
        self._hold_reason = ("fault reset: holding the measured position" if after_reset
                             else "enabled: holding the measured position")
        self.state, self._starting_since = STARTING, now
        self.reason = "waiting for the drives to report enabled"
        if self.drives.ready:
            self._confirmed(now)
        else:
            self._event(f"{STARTING}: {self.reason}")
        return True, self.reason

    def _confirmed(self, now: float) -> None:
        self.state = HOLD
        self.reason = self._hold_reason
        if self._retreat is not None:
            ref, self._retreat = self._retreat, None
            self.reason = (f"enabled at a point outside the usable workspace; retreating "
                           f"{1e3 * ref.retreat_distance:.1f} mm to a usable point")
            self._event(self.reason)
            self._start(ref, now)
            return
        if self._hold_unusable:
            self.reason = f"{self.reason} (outside the usable workspace: {self._hold_unusable})"
        self._event(self.reason)

    def disable(self) -> tuple[bool, str]:
        """IDLE now (use request_stop while the arm may move: this one does not stop it)."""
        self._new_epoch()
        self.state, self.reason = IDLE, "disabled by request"
        self.wants_drives_off = True
        self._event(self.reason)
        return True, self.reason

    # ------------------------------------------------------------ controlled stops (category 1)
    def request_stop(self, now: float, q, v, why: str, then: ControllerState = IDLE) -> tuple[bool, str]:
        """Bring the arm to rest under control, then the drives off, then `then` (IDLE for a
        deactivate or an exit, FAULT for a fault): a running trajectory stops on its path, a
        held arm ramps its measured speed to zero.  Returns (ok, message)."""
        st = self.state
        if st in (IDLE, FAULT):
            return True, f"not commanding ({st})"
        if st == STARTING:                   # nothing moves yet: the brakes are still on
            self._new_epoch()
            self.state, self.reason = (then, why)
            self.wants_drives_off = True
            self._event(f"{then}: {why}")
            return True, self.reason
        if st == STOPPING:
            if then == FAULT and self._stop_then != FAULT:
                self._stop_then, self._stop_why = FAULT, why
            return True, f"already stopping ({self.reason})"
        self.stops += 1
        self._stop_then, self._stop_why, self._stop_t0 = then, why, now
        self._settle_end = None
        self.wants_drives_off = False
        ref = self.ref
        if st == TRACKING and ref is not None:
            if not ref.stop_reason:          # on its path; an aborted one is already stopping on it
                k = min(max(int(round((now - ref.t0) * self.cfg.update_rate)), 0), ref.n - 1)
                self._abort(k, now, why, count=False)
            self._goal = None
        else:
            self._ramp_stop(now, q, v, why)
        self.state = STOPPING
        ref = self.ref
        dur = 0.0 if ref is None else (ref.n - 1) * self.cfg.dt
        self._stop_deadline = now + dur + STOP_SETTLE + DRIVES_OFF_WAIT
        self.reason = (f"{why}: controlled stop, at rest in {dur:.3f} s, then the drives off"
                       + (" (FAULT)" if then == FAULT else ""))
        self._event(f"{STOPPING}: {self.reason}")
        return True, self.reason

    def _ramp_stop(self, now: float, q, v, why: str) -> None:
        """Every joint from its measured state to rest on a ramp (re-seeded: no jump)."""
        a = STOP_DECELERATION_SHARE * self.admission.joint_acceleration_limits()
        Q, QD, QDD = ramp_to_rest(q, v, a, self.cfg.update_rate)
        self._new_epoch_keep_stop()
        self.ref = Reference(now, Q, QD, QDD, label="controlled stop", after_tracking=True, epoch=self.epoch,
                             stop_reason=why)
        self._ff_k = self._ff_next_k = -10 ** 9

    def _new_epoch_keep_stop(self) -> None:
        self.epoch += 1                      # targets validated before the stop are dropped
        self._retreat = None
        self._goal = None

    def _fault_stop(self, now: float, q, v, why: str) -> None:
        """A supervision violation with trustworthy feedback: controlled stop, then FAULT."""
        self.ref = None                      # the arm is off its reference: ramp from where it is
        self.state = HOLD
        self.request_stop(now, q, v, why, FAULT)
        self._event(f"FAULT pending: {why}")

    def _stop_at_rest(self, q_end, now: float) -> None:
        """The stop's reference has ended: hold there until at rest, then ask for the drives off."""
        self._hold_still(q_end)
        self.state = STOPPING
        self._settle_end = now + STOP_SETTLE

    def _end_stop(self, now: float, what: str, cut: bool = False) -> None:
        """The stop is over (the drives are off) or cut: IDLE or FAULT, as requested."""
        then = self._stop_then or FAULT
        if cut or self.drives.state == DriveState.FAULT:
            then = FAULT
        dur = now - self._stop_t0
        self._new_epoch()
        self.wants_drives_off = True
        tail = f"torque cut after {dur:.3f} s: {what}" if cut else f"stopped in {dur:.3f} s, {what}"
        if self.drives.state == DriveState.FAULT and "drives fault" not in tail:
            tail += f"; {self.drives.describe()}"
        self.state, self.reason = then, f"{self._stop_why}; {tail}"
        self._event(f"{then}: {self.reason}")

    def fault(self, reason: str) -> None:
        """Category 0: commands stop now and the drives are asked off (their quick stop acts).
        For lost or untrusted feedback and faults of the drives; a violation whose feedback is
        still good stops under control first (_fault_stop)."""
        if self.state != FAULT:
            self._new_epoch()
            self.state, self.reason = FAULT, reason
            self.wants_drives_off = True
            self._event(f"FAULT: {reason}")

    def clear_fault(self) -> tuple[bool, str]:
        """FAULT -> IDLE (the shell then enables again, which re-seeds from the measured state)."""
        if self.state != FAULT:
            return True, f"no fault to clear (state {self.state})"
        self._new_epoch()
        self.state, self.reason = IDLE, "fault cleared"
        self._event(self.reason)
        return True, self.reason

    def reset(self, now: float, q, v) -> tuple[bool, str]:
        """FAULT -> HOLD (through STARTING while the drives have not confirmed), re-seeding the
        reference from the measured state (no jump)."""
        if self.state != FAULT:
            return True, f"no fault to reset (state {self.state})"
        self.clear_fault()
        return self.enable(now, q, v, after_reset=True)

    def _hold_still(self, q) -> None:
        """Freeze the reference at q (rad) with its gravity torque as feedforward."""
        self.hold_q = tuple(float(x) for x in q)
        zero = (0.0, 0.0, 0.0)
        self.hold_p = None
        try:
            self.hold_p = self.fast.fk(*self.hold_q)
            self.hold_tau = self.fast.inverse_dynamics(self.hold_p, zero, zero)[3]
        except (WorkspaceError, ValueError, ZeroDivisionError):
            # a pose the Cartesian path cannot take (e.g. a singular one): gravity from h(q, 0)
            _, h, _ = self.fast.joint_space(self.hold_q, zero)
            self.hold_tau = tuple(h)
        self.ff = self.hold_tau
        self.last_des = (list(self.hold_q), [0.0, 0.0, 0.0])
        self.ref = None
        self.state = HOLD

    def set_gains(self, gains) -> None:
        """PID gains changed at run time (loop thread, between ticks; bumpless, see JointPID)."""
        self.reconfigure(replace(self.cfg, gains=tuple(gains)))

    def set_robot(self, robot: DeltaRobot) -> None:
        """A new model (robot.payload changed; loop thread, between two ticks; the caller refuses
        it while TRACKING).  In HOLD the gravity feedforward becomes the new model's at once: the
        torque steps by what the new payload itself means, and the PID integral that carried the
        mismatch unwinds."""
        self.robot, self.fast, self.P = robot, robot.fast, robot.params
        self.admission = Admission(robot, self.cfg)
        M0, _ = robot.joint_space(robot.inverse_kinematics(np.array(self.P.home)), np.zeros(3))
        self.M0_diag = tuple(float(M0[i, i]) for i in range(3))
        if self.state in (HOLD, STARTING) and self.hold_q is not None:
            st = self.state
            self._hold_still(self.hold_q)
            self.state = st

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """Live parameters (loop thread, between two ticks): new gains bumplessly (JointPID), new
        limits and tolerances for the next target and the next check, a new mode from the next
        tick (the caller refuses that while TRACKING).  The rates cannot change."""
        if (cfg.update_rate, cfg.dynamics_rate) != (self.cfg.update_rate, self.cfg.dynamics_rate):
            raise ValueError("update_rate / dynamics_rate cannot change at run time")
        if cfg.torque_limit is None:
            cfg = replace(cfg, torque_limit=self.P.drive_torque_limit)
        if cfg.gains != self.cfg.gains:
            self.pid.set_gains(tuple(cfg.gains))
        self.cfg = cfg
        self.admission = Admission(self.robot, cfg)

    @property
    def integral_peak(self) -> float:
        """N m, the largest PID integral term of the three joints (a sustained one means the
        model's gravity or inertia is off, e.g. the payload)."""
        return max(abs(x) for x in self.pid.integ)

    def hold_at(self, q, v, now: float) -> None:
        """Enter HOLD at a measured position, bumpless (PID filter seeded with the measured rate,
        integral empty).  A point outside the usable workspace gets a retreat move, started once
        the drives confirm."""
        self._hold_still(q)
        self.pid.reset(v_meas=v)
        self._hold_unusable = ""
        try:
            p = np.array(self.fast.fk(*self.hold_q))
        except WorkspaceError as e:
            self._hold_unusable = str(e)
            return
        code, reason = self.robot.workspace_check(p)
        if code:
            self._hold_unusable = reason
            try:
                self._retreat = self._plan_retreat(p, now)
            except TrajectoryRejected as e:
                self._hold_unusable = f"{reason}; no retreat move: {e}"
                self._event(f"no retreat move from {np.round(p, 4).tolist()} m: {e}")

    def _plan_retreat(self, p0: np.ndarray, now: float) -> Reference:
        """A jerk-limited move (goal limits) from the measured point, at rest, along the line to
        home to the first usable point plus retreat_margin; validated like any target except that
        its first samples may lie outside the usable workspace."""
        home = np.array(self.P.home)
        d = float(np.linalg.norm(home - p0))
        s = np.linspace(0.0, 1.0, max(2, int(d / 5e-4) + 1))
        pts = p0 + s[:, None] * (home - p0)
        code, *_ = kin.workspace_check(self.P, pts)
        good = np.flatnonzero(code == 0)
        if not len(good):
            raise TrajectoryRejected("no usable point on the line to home")
        target = pts[min(len(pts) - 1, good[0] + int(math.ceil(self.cfg.retreat_margin / max(d, 1e-9) * (len(pts) - 1))))]
        c = self.cfg
        mv = ruckig_move(p0, np.zeros(3), np.zeros(3), target, c.approach_velocity, c.approach_acceleration,
                         c.approach_jerk, rate_hz=c.dynamics_rate)
        ref = self.admission.cartesian(self.snapshot(), mv.t_pts, mv.p, mv.v, mv.a, now,
                                       "retreat into the usable workspace", allow_prefix=False, unusable_start_ok=True)
        ref.retreat_distance = float(np.linalg.norm(target - p0))
        return ref

    # ------------------------------------------------------------ trajectories
    # Admission (admission.py) validates against a snapshot of the reference state and the tick
    # starts the result (install); a node takes the snapshot on its loop thread, validates in its
    # I/O thread and hands the Reference over.  `start` is the controller time (s) at which the
    # trajectory's t = 0 will be played.
    def snapshot(self) -> ReferenceSnapshot:
        """The reference state admission needs, at this instant (call it on the loop thread)."""
        ref = self.ref if self.state in (TRACKING, STOPPING) else None
        return ReferenceSnapshot(self.state, self.epoch, None if self.hold_q is None else tuple(self.hold_q),
                                 tuple(self.last_des), ref, ref.t0 if ref is not None else 0.0)

    def current_reference_state(self, now: float):
        """Desired Cartesian (p, v, a) right now (m, m/s, m/s^2)."""
        return self.admission.reference_state(self.snapshot(), now)

    def prepare_cartesian(self, t_pts, p, v=None, a=None, start: float = 0.0, label: str = "cartesian",
                          snap: ReferenceSnapshot | None = None) -> Reference:
        """Validate a platform trajectory (times from start, s; points m, m/s, m/s^2) against `snap`
        (default: a snapshot now); raises TrajectoryRejected."""
        return self._counted(lambda: self.admission.cartesian(snap or self.snapshot(), t_pts, p, v, a, start, label))

    def prepare_joint(self, t_pts, q, qd=None, qdd=None, start: float = 0.0, label: str = "joint",
                      snap: ReferenceSnapshot | None = None) -> Reference:
        """Validate a joint-space trajectory (rad, rad/s, rad/s^2); raises TrajectoryRejected."""
        return self._counted(lambda: self.admission.joint(snap or self.snapshot(), t_pts, q, qd, qdd, start, label))

    def prepare_goal(self, goal, start: float = 0.0, snap: ReferenceSnapshot | None = None) -> Reference:
        """Plan a jerk-limited move (ruckig) from the reference state at `start` to `goal` (m)."""
        return self._counted(lambda: self.admission.goal(snap or self.snapshot(), goal, start))

    def _counted(self, fn):
        try:
            return fn()
        except TrajectoryRejected:
            self.rejected += 1          # the caller reports it (exception message)
            raise

    def install(self, ref: Reference, now: float):
        """Start a prepared reference (real-time thread).  Returns (ok, message).

        A reference handed over after its start time (validation outlasted start_lead) never
        starts in the past - that would jump the reference into its middle: from HOLD it starts
        now from its first point (the held point it was validated against); a preemption, whose
        splice point has gone by, is rejected."""
        late = now - ref.t0
        if late <= 0.5 * self.cfg.dt:
            return self._start(ref, ref.t0 if late >= -0.5 * self.cfg.dt else now)
        if ref.after_tracking:
            self.rejected += 1
            msg = (f"rejected: {ref.label} arrived {1e3 * late:.1f} ms after its start time; a late "
                   f"preemption would jump the reference (resend it with a later start)")
            self._event(msg)
            return False, msg
        ok, msg = self._start(ref, now)
        if ok:
            self._event(f"{ref.label} started {1e3 * late:.1f} ms after its requested start (validation took longer)")
        return ok, msg

    def submit_cartesian(self, t_pts, p, v=None, a=None, now: float = 0.0, label: str = "cartesian"):
        """prepare + install at `now` (single-threaded use: lockstep, tests)."""
        return self._submit(lambda: self.prepare_cartesian(t_pts, p, v, a, now, label), now)

    def submit_joint(self, t_pts, q, qd=None, qdd=None, now: float = 0.0, label: str = "joint"):
        return self._submit(lambda: self.prepare_joint(t_pts, q, qd, qdd, now, label), now)

    def submit_goal(self, goal, now: float = 0.0):
        return self._submit(lambda: self.prepare_goal(goal, now), now)

    def _submit(self, prep, now):
        try:
            ref = prep()
        except TrajectoryRejected as e:
            return False, f"rejected: {e}"
        return self._start(ref, now)

    def _start(self, ref: Reference, now: float):
        if ref.epoch != self.epoch:
            self.rejected += 1
            msg = (f"rejected: {ref.label} was validated before the controller was last enabled, reset, "
                   f"disabled or faulted; it is dropped (resend it)")
            self._event(msg)
            return False, msg
        if self.state not in (HOLD, TRACKING) or (ref.after_tracking != (self.state == TRACKING)):
            if self.state in (HOLD, TRACKING):
                self.rejected += 1
                msg = (f"rejected: validated while {'TRACKING' if ref.after_tracking else 'HOLD'} but the "
                       f"controller is now {self.state}; resend")
                self._event(msg)
                return False, msg
            self.rejected += 1
            msg = f"rejected: controller is {self.state} ({self.reason}); enable or reset first"
            self._event(msg)
            return False, msg
        preempt = self.state == TRACKING
        self._goal = None                   # a new target ends the previous one's goal check
        self.result = None
        ref.t0 = now
        self.ref = ref
        self._ff_k = self._ff_next_k = -10 ** 9
        self.state = TRACKING
        self.accepted += 1
        dur = (ref.n - 1) * self.cfg.dt
        msg = (f"{'preempted by' if preempt else 'tracking'} {ref.label}: {dur:.3f} s, "
               f"peak predicted torque {np.round(ref.peak_tau, 2).tolist()} N m")
        self.reason = msg
        self._event(msg)
        return True, msg

    # ------------------------------------------------------------ the 5 kHz tick
    def tick(self, now: float, q, v, fb_time: float):
        """One PID tick at controller time `now` (s) with feedback (q rad, v rad/s) stamped
        `fb_time` (s, same clock).  Returns the torque command (3-tuple, N m) or None."""
        st = self.state
        if st == IDLE or st == FAULT:
            return None
        if now - fb_time > self.cfg.feedback_timeout:
            self.fault(f"stale feedback: newest joint feedback is {1e3 * (now - fb_time):.1f} ms old "
                       f"(limit {1e3 * self.cfg.feedback_timeout:.1f} ms); commands stopped")
            return None
        c = self.cfg
        if st == STOPPING:
            if self.wants_drives_off and self.drives.state != DriveState.ENABLED:
                self._end_stop(now, f"{self.drives.describe()}")
                return None
            if not self.drives.ready:
                self._end_stop(now, f"{self.drives.describe()} during the stop", cut=True)
                return None
            if now > self._stop_deadline:
                self._end_stop(now, f"the stop did not end within {self._stop_deadline - self._stop_t0:.3f} s",
                               cut=True)
                return None
        why = self._supervise(now, q, v, st)
        if why:
            if st == STOPPING:
                self._end_stop(now, f"{why} during the stop", cut=True)
                return None
            if st == STARTING:
                self.fault(f"{why} before the drives were enabled")
                return None
            if not self.drives.ready:
                self.fault(f"{self.drives.describe()} while the controller was {st}; commands stopped")
                return None
            self._fault_stop(now, q, v, why)
            st = STOPPING
        if st == STARTING:
            if self.drives.ready:
                self._confirmed(now)
                st = self.state
            elif now - self._starting_since > c.drive_enable_timeout:
                self.fault(f"{self.drives.describe()}: not enabled for this controller within "
                           f"{c.drive_enable_timeout:g} s of enable")
                return None
            else:
                self.pid.reset(v_meas=v)        # nothing moves yet: the integral stays empty
                return self._hold_tick(q, v, now)
        elif st != STOPPING and not self.drives.ready:
            self.fault(f"{self.drives.describe()} while the controller was {st}; commands stopped")
            return None
        slot = int(now * c.dynamics_rate + 1e-6)          # the 1 kHz slot, by time (sim time)
        tick_ff = slot != self._mh_slot
        self.ticks += 1
        self.did_ff = False
        ref = self.ref
        if st == TRACKING or (st == STOPPING and ref is not None):
            k = int(round((now - ref.t0) * c.update_rate))
            if k >= ref.n:
                if st == STOPPING:
                    self._stop_at_rest(ref.q[-1], now)
                else:
                    self._finished(ref, now)
                return self._hold_tick(q, v, now)
            k = max(k, 0)
            qr, vr = ref.q[k].tolist(), ref.qd[k].tolist()
            self.last_des = (qr, vr)
            if not ref.stop_reason:
                # constraints.<joint>.trajectory every tick (unrolled: ~1 us), the path at dynamics_rate
                t0, t1, t2 = c.joint_trajectory_tolerance
                if ((t0 and abs(qr[0] - q[0]) > t0) or (t1 and abs(qr[1] - q[1]) > t1)
                        or (t2 and abs(qr[2] - q[2]) > t2)):
                    self._abort_joint(k, now, qr, q)
                else:
                    if ref.p is not None and c.cartesian_trajectory_tolerance and slot != self._check_slot:
                        self._check_slot = slot
                        d = self._platform_distance(q, ref.p[k])
                        if d > c.cartesian_trajectory_tolerance:
                            self._abort(k, now, f"platform {1e3 * d:.2f} mm from the path (constraints.cartesian."
                                                f"trajectory {1e3 * c.cartesian_trajectory_tolerance:g} mm)")
                if self.ref is not ref:
                    ref, k = self.ref, 0                # the stop's first sample is this one
            u = self.pid.update(qr, vr, q, v)
            mode = c.mode
            if mode == ControlMode.PID:
                tau = u
            elif mode == ControlMode.PID_FF:
                # 1 kHz: a new feedforward every `decimation` ticks of this reference
                if not (0 <= k - self._ff_k < c.decimation):
                    self.did_ff = True
                    if c.ff_interpolation:
                        # the previous update's look-ahead is exactly this update's value when
                        # the ticks are regular: one inverse-dynamics call per update, not two
                        contiguous = k == self._ff_k + c.decimation and self._ff_next_k == k
                        self.ff = self._ff_next if contiguous else self._ff_at(k)
                        self._ff_next_k = min(k + c.decimation, ref.n - 1)
                        self._ff_next = self._ff_at(self._ff_next_k)
                    else:
                        self.ff = self._ff_at(k)
                    self._ff_k = k
                if c.ff_interpolation:
                    w = (k - self._ff_k) / c.decimation
                    f0, f1 = self.ff, self._ff_next
                    ff = (f0[0] + w * (f1[0] - f0[0]), f0[1] + w * (f1[1] - f0[1]), f0[2] + w * (f1[2] - f0[2]))
                else:
                    ff = self.ff
                tau = (u[0] + ff[0], u[1] + ff[1], u[2] + ff[2])
            else:  # computed torque
                if tick_ff or self._Mh is None:
                    self.did_ff = True
                    self._mh_slot = slot
                    M, h, _ = self.fast.joint_space(tuple(q), tuple(v))
                    self._Mh = (M, h)
                M, h = self._Mh
                qdd = ref.qdd[k]
                m0 = self.M0_diag
                acc = (qdd[0] + u[0] / m0[0], qdd[1] + u[1] / m0[1], qdd[2] + u[2] / m0[2])
                tau = tuple(M[r][0] * acc[0] + M[r][1] * acc[1] + M[r][2] * acc[2] + h[r] for r in range(3))
            self.last_u = tuple(u)
        else:
            if st == STOPPING and not self.wants_drives_off and (
                    now >= self._settle_end or max(abs(v[0]), abs(v[1]), abs(v[2])) < REST_SPEED):
                self.wants_drives_off = True          # at rest, holding: now the drives off
                self.reason = f"{self._stop_why}: at rest after {now - self._stop_t0:.3f} s, drives off"
                self._event(f"{STOPPING}: {self.reason}")
            if self._goal is not None and slot != self._check_slot:
                self._check_slot = slot
                self._check_goal(now, q)
            return self._hold_tick(q, v, now)
        lim = c.torque_limit
        tau = (max(-lim, min(lim, tau[0])), max(-lim, min(lim, tau[1])), max(-lim, min(lim, tau[2])))
        self.last_tau = tau
        self._last_cmd_t = now
        return tau

    # ------------------------------------------------------------ supervision (supervision.py)
    def _supervise(self, now: float, q, v, st) -> str:
        """'' or what the arm did wrong: following error (joints every tick, the platform at
        dynamics_rate), joint speed, command age."""
        sv = self.cfg.supervision
        ref = self.ref
        if ref is not None and st in (TRACKING, STOPPING):
            k = min(max(int(round((now - ref.t0) * self.cfg.update_rate)), 0), ref.n - 1)
            qr = ref.q[k]
            pr = None if ref.p is None else ref.p[k]
        else:
            qr, pr, k = self.hold_q, self.hold_p, -1
        w = STOP_WINDOW_FACTOR if st == STOPPING else 1.0
        fe = sv.following_error
        e0, e1, e2 = abs(qr[0] - q[0]), abs(qr[1] - q[1]), abs(qr[2] - q[2])
        if (fe[0] and e0 > w * fe[0]) or (fe[1] and e1 > w * fe[1]) or (fe[2] and e2 > w * fe[2]):
            j = next(j for j, e in enumerate((e0, e1, e2)) if fe[j] and e > w * fe[j])
            n = self.P.joint_names[j]
            return (f"{n} following error {(e0, e1, e2)[j]:.4f} rad (supervision.{n}.following_error "
                    f"{w * fe[j]:g} rad)")
        vmax = w * sv.max_joint_speed
        if vmax and (abs(v[0]) > vmax or abs(v[1]) > vmax or abs(v[2]) > vmax):
            j = max(range(3), key=lambda i: abs(v[i]))
            return (f"{self.P.joint_names[j]} at {v[j]:.2f} rad/s (supervision.max_joint_speed "
                    f"{sv.max_joint_speed:g} rad/s" + (", x2 during a stop)" if w > 1 else ")"))
        age = now - self._last_cmd_t
        if sv.max_command_age and st != STARTING and age > w * sv.max_command_age + 1e-9:
            return (f"commands starved: the newest command answered feedback {1e3 * age:.1f} ms old "
                    f"(supervision.max_command_age {1e3 * sv.max_command_age:g} ms); the drives ran on a held torque")
        cf = sv.cartesian_following_error
        if cf and pr is not None:
            slot = int(now * self.cfg.dynamics_rate + 1e-6)
            if slot != self._sup_slot:
                self._sup_slot = slot
                d = self._platform_distance(q, pr)
                if d > w * cf:
                    return (f"platform {1e3 * d:.2f} mm from its desired point (supervision.cartesian."
                            f"following_error {1e3 * w * cf:g} mm)")
        return ""

    # ------------------------------------------------------------ constraints (JTC's names)
    def _platform_distance(self, q, p_ref) -> float:
        """m, measured platform (FK of q) to p_ref; inf where FK has no solution."""
        try:
            x, y, z = self.fast.fk(*q)
        except (WorkspaceError, ValueError, ZeroDivisionError):
            return math.inf
        return math.sqrt((x - p_ref[0]) ** 2 + (y - p_ref[1]) ** 2 + (z - p_ref[2]) ** 2)

    def _abort_joint(self, k: int, now: float, qr, q) -> None:
        tol, names = self.cfg.joint_trajectory_tolerance, self.P.joint_names
        j = next(j for j in (0, 1, 2) if tol[j] and abs(qr[j] - q[j]) > tol[j])
        self._abort(k, now, f"{names[j]} {abs(qr[j] - q[j]):.4f} rad from its reference "
                            f"(constraints.{names[j]}.trajectory {tol[j]:g} rad)")

    def _abort(self, k: int, now: float, why: str, count: bool = True) -> None:
        """A path tolerance is violated at reference sample k: the reference stops on its path
        (path_stop.py: decelerating within the acceleration limits trajectories are held to), then HOLD.
        Planned here, on the loop thread: 0.8 ms for a stop from the 7 m/s line (600 samples),
        once per abort - the drives hold the last command for those 4 periods."""
        r, c = self.ref, self.cfg
        jdec = self.admission.joint_acceleration_limits()
        q, qd, qdd, p, pd, pdd = stop_on_path(r.q, r.qd, r.qdd, r.p, r.pd, r.pdd, k, c.update_rate, jdec,
                                              c.max_cartesian_acceleration / math.sqrt(3))
        self.ref = Reference(now, q, qd, qdd, p, pd, pdd, label=f"stop on the path of {r.label}",
                             peak_tau=r.peak_tau, after_tracking=True, epoch=self.epoch, stop_reason=why)
        self._ff_k = self._ff_next_k = -10 ** 9
        self.aborted += count
        self.reason = (f"aborted {r.label} at t={k * c.dt:.4f} s: {why}; stopping on the path in "
                       f"{(len(q) - 1) * c.dt:.3f} s")
        self._event(self.reason)

    def _finished(self, ref: Reference, now: float) -> None:
        self._hold_still(ref.q[-1])         # the PID keeps its state: bumpless
        if ref.stop_reason:
            self.reason = f"stopped on the path after an abort ({ref.stop_reason}): holding"
            self.result = TrajectoryResult.PATH_TOLERANCE_VIOLATED
        else:
            self.reason = "trajectory finished: holding its last point"
            self._goal = GoalCheck(now, ref.label, None if ref.p is None else tuple(ref.p[-1].tolist()))
        self._event(self.reason)

    def _check_goal(self, now: float, q) -> None:
        """JTC's goal check: every joint within constraints.<joint>.goal of the last point, the
        platform within constraints.cartesian.goal (Cartesian trajectories) and every joint's
        speed over the last check period within stopped_velocity_tolerance; reported once, either
        way (HOLD continues)."""
        g, c = self._goal, self.cfg
        q = tuple(q)
        if g.q_prev is None:
            g.q_prev, g.t_prev = q, now
            return
        dt = now - g.t_prev
        speed = max(abs(a - b) for a, b in zip(q, g.q_prev)) / dt if dt > 0 else math.inf
        g.q_prev, g.t_prev = q, now
        names, jg = self.P.joint_names, c.joint_goal_tolerance
        misses = [f"{names[j]} {abs(self.hold_q[j] - q[j]):.4f} rad from its goal (constraints.{names[j]}.goal "
                  f"{jg[j]:g} rad)" for j in (0, 1, 2) if jg[j] and abs(self.hold_q[j] - q[j]) > jg[j]]
        d = None
        if g.p_goal is not None and c.cartesian_goal_tolerance:
            d = self._platform_distance(q, g.p_goal)
            if d > c.cartesian_goal_tolerance:
                misses.append(f"platform {1e3 * d:.3f} mm from its goal (constraints.cartesian.goal "
                              f"{1e3 * c.cartesian_goal_tolerance:g} mm)")
        if speed > c.stopped_velocity_tolerance:
            misses.append(f"joints moving at {speed:.4f} rad/s (constraints.stopped_velocity_tolerance "
                          f"{c.stopped_velocity_tolerance:g} rad/s)")
        late = now - g.t_end
        if not misses:
            self.goals_reached += 1
            self.result = TrajectoryResult.SUCCESSFUL
            err = max(abs(a - b) for a, b in zip(self.hold_q, q))
            self.reason = (f"trajectory finished: goal reached {1e3 * late:.1f} ms after its end (joint error "
                           f"{err:.2g} rad" + ("" if d is None else f", platform {1e3 * d:.3f} mm") + "); holding")
        elif c.goal_time and late > c.goal_time:
            self.goals_missed += 1
            self.result = TrajectoryResult.GOAL_TOLERANCE_VIOLATED
            self.reason = (f"trajectory finished, goal not reached within constraints.goal_time {c.goal_time:g} s: "
                           + "; ".join(misses) + "; holding its last point")
        else:
            return
        self._goal = None
        self._event(self.reason)

    def _hold_tick(self, q, v, now: float | None = None):
        u = self.pid.update(self.hold_q, (0.0, 0.0, 0.0), q, v)
        g = self.hold_tau
        self.last_u = tuple(u)
        lim = self.cfg.torque_limit
        tau = (max(-lim, min(lim, u[0] + g[0])), max(-lim, min(lim, u[1] + g[1])), max(-lim, min(lim, u[2] + g[2])))
        self.last_tau = tau
        if now is not None:
            self._last_cmd_t = now
        return tau

    def _ff_at(self, k: int):
        r = self.ref
        if r.p is not None:
            return self.fast.inverse_dynamics(r.p[k].tolist(), r.pd[k].tolist(), r.pdd[k].tolist())[3]
        M, h, _ = self.fast.joint_space(tuple(r.q[k].tolist()), tuple(r.qd[k].tolist()))
        a = r.qdd[k]
        return tuple(M[i][0] * a[0] + M[i][1] * a[1] + M[i][2] * a[2] + h[i] for i in range(3))

    def desired_cartesian(self, now: float):
        """(p, v) desired now, or None."""
        try:
            p, v, _ = self.current_reference_state(now)
            return p, v
        except TrajectoryRejected:
            return None
