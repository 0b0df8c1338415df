"""Admission of targets (no ROS, no live state): a target trajectory or goal, a snapshot of the
controller's reference state and the limits in, a prepared :class:`Reference` or a
:class:`TrajectoryRejected` out.

The node validates in its I/O thread against a :class:`ReferenceSnapshot` that the loop thread
took at one instant (``ControllerCore.snapshot``) and hands the Reference to the loop through one
queue; the tick (``ControllerCore.install``) starts it only if the controller is still in the
state and epoch the snapshot showed.  Everything is checked before anything moves: finite,
increasing times, workspace and singularity margins, joint speed/acceleration limits, a start that
continues the current reference, an end at rest, and the feedforward torque predicted by one
batch inverse-dynamics call.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import dynamics as dyn
from ..model import kinematics as kin
from ..model.kinematics import REASONS
from ..model.robot import DeltaRobot
from ..shared.states import HOLD, STOPPING, TRACKING, ControllerState
from .tolerances import SegmentTolerances
from .trajectory import catmull_rom_rates, hermite_sample, ruckig_blend, ruckig_move, ruckig_stop


def sample_index(t0: float, t: float, rate: float, n: int | None = None) -> int:
    """The sample a reference started at t0 plays at controller time t (rate: samples per
    second): the one formula, rounded to the nearest sample; clamped to [0, n - 1] if n is given."""
    k = int(round((t - t0) * rate))
    return k if n is None else min(max(k, 0), n - 1)


BLEND_ACCELERATION_SHARE = 0.5     # of the joint acceleration limits, for a preemption's blend


class TrajectoryRejected(ValueError):
    """A target trajectory failed validation; the message says what and where."""


@dataclass
class Reference:
    """Desired motion sampled at the PID rate, starting at controller time t0 (s)."""

    t0: float
    q: np.ndarray                 # (n, 3) rad
    qd: np.ndarray                # (n, 3) rad/s
    qdd: np.ndarray               # (n, 3) rad/s^2
    p: np.ndarray | None = None   # (n, 3) m, Cartesian desired (None for joint trajectories)
    pd: np.ndarray | None = None
    pdd: np.ndarray | None = None
    label: str = ""
    peak_tau: np.ndarray = field(default_factory=lambda: np.zeros(3))
    after_tracking: bool = False      # validated against a running trajectory (a preemption)
    epoch: int = 0                    # the controller's epoch it was validated in (see ControllerCore.epoch)
    retreat_distance: float = 0.0     # m, for a retreat move into the usable workspace
    stop_reason: str = ""             # set: this is the stop on the path after an abort (why it was aborted)
    stop_result: str = "PATH_TOLERANCE_VIOLATED"   # the TrajectoryResult once that stop is over
    tolerances: SegmentTolerances | None = None   # a FollowJointTrajectory goal's own (None: the parameters')
    tag: object = None                # who sent it (an action goal's id), kept by its stop
    # a preemption: the running reference it was planned to continue from its start time t0
    # (the tick installs it only while that one still runs: handover.install)
    continues: "Reference | None" = None

    @property
    def n(self) -> int:
        return len(self.q)


@dataclass(frozen=True)
class ReferenceSnapshot:
    """The loop's reference state at one instant, all that admission reads of it."""
    state: ControllerState
    epoch: int
    hold_q: tuple | None                 # rad, the held position (HOLD)
    last_des: tuple                      # (q, q_dot) last commanded reference, or (None, ...)
    ref: Reference | None                # the running reference (TRACKING); not changed once started
    ref_t0: float = 0.0                  # its start time (s, controller time)


class Admission:
    """Validates targets for one robot and controller configuration: pure functions of
    (snapshot, target) that return a Reference or raise TrajectoryRejected."""

    def __init__(self, robot: DeltaRobot, cfg):
        self.robot, self.cfg, self.P = robot, cfg, robot.params

    def desired_cartesian(self, snap: ReferenceSnapshot, now: float):
        """(p, v) desired at controller time `now` (m, m/s), or None."""
        try:
            p, v, _ = self.reference_state(snap, now)
            return p, v
        except TrajectoryRejected:
            return None

    def reference_state(self, snap: ReferenceSnapshot, now: float):
        """Desired Cartesian (p, v, a) at controller time `now` (m, m/s, m/s^2), from the snapshot."""
        if snap.state in (TRACKING, STOPPING) and snap.ref is not None:
            k = sample_index(snap.ref_t0, now, self.cfg.update_rate, snap.ref.n)
            if snap.ref.p is not None:
                return snap.ref.p[k].copy(), snap.ref.pd[k].copy(), snap.ref.pdd[k].copy()
            q, qd = snap.ref.q[k], snap.ref.qd[k]
            J = self.robot.jacobian(self.robot.forward_kinematics(q))
            return self.robot.forward_kinematics(q), np.linalg.solve(J, qd), np.zeros(3)
        if snap.hold_q is not None:
            return np.array(self.robot.fast.fk(*snap.hold_q)), np.zeros(3), np.zeros(3)
        raise TrajectoryRejected("controller has no position yet (no feedback / not enabled)")

    def reference_joint_state(self, snap: ReferenceSnapshot, t: float):
        """The joint reference (q, q_dot, q_ddot) at controller time t (rad, rad/s, rad/s^2): the
        running reference's own sample at t (it is fixed once started, so a start planned for a
        later t continues exactly what the tick will command then), or the held position."""
        if snap.state in (TRACKING, STOPPING) and snap.ref is not None:
            k = sample_index(snap.ref_t0, t, self.cfg.update_rate, snap.ref.n)
            return snap.ref.q[k].copy(), snap.ref.qd[k].copy(), snap.ref.qdd[k].copy()
        q = snap.hold_q if snap.hold_q is not None else snap.last_des[0]
        if q is None:
            raise TrajectoryRejected("controller has no position yet (no feedback / not enabled)")
        return np.array(q, dtype=float), np.zeros(3), np.zeros(3)

    def goal(self, snap: ReferenceSnapshot, goal, now: float) -> Reference:
        """Plan the ruckig move and validate it like any Cartesian trajectory."""
        try:
            g = np.asarray(goal, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise TrajectoryRejected(f"goal must be 3 numbers (x, y, z) m, got {goal!r}") from None
        if not np.isfinite(g).all():
            raise TrajectoryRejected(f"goal {g} is not finite")
        code, reason = self.robot.workspace_check(g)
        if code:
            raise TrajectoryRejected(f"goal {np.round(g, 4).tolist()} m is not usable ({reason})")
        p0, v0, a0 = self.reference_state(snap, now)
        c = self.cfg
        vl, al, jl = c.approach_velocity, c.approach_acceleration, c.approach_jerk
        sv, sa = float(np.linalg.norm(v0)), float(np.linalg.norm(a0))
        if sv > vl * (1 + 1e-6) or sa > al * (1 + 1e-6):
            raise TrajectoryRejected(
                f"the running trajectory moves at {sv:.3g} m/s and {sa:.3g} m/s^2 at the goal's start, beyond "
                f"goal.max_velocity {vl:g} m/s / goal.max_acceleration {al:g} m/s^2: a goal cannot blend from it "
                "within its limits; send it when the trajectory has ended (or preempt with a trajectory)")
        mv = ruckig_move(p0, v0, a0, g, vl, al, jl, rate_hz=c.dynamics_rate)
        pv, pa = float(np.linalg.norm(mv.v, axis=1).max()), float(np.linalg.norm(mv.a, axis=1).max())
        if pv > vl * 1.001 or pa > al * 1.001:
            raise TrajectoryRejected(f"the planned goal move would reach {pv:.3g} m/s / {pa:.3g} m/s^2, beyond "
                                     f"goal.max_velocity {vl:g} / goal.max_acceleration {al:g}")
        return self.cartesian(snap, mv.t_pts, mv.p, mv.v, mv.a, now, "goal", allow_prefix=False)

    def _check_points(self, t_pts, arrays, names, dim_name):
        if t_pts.ndim != 1 or len(t_pts) == 0:
            raise TrajectoryRejected("empty trajectory (no points)")
        if not np.isfinite(t_pts).all():
            raise TrajectoryRejected("time_from_start contains NaN/inf")
        if t_pts[0] < 0:
            raise TrajectoryRejected(f"time_from_start must be >= 0, first point has {t_pts[0]} s")
        dt = np.diff(t_pts)
        if (dt <= 0).any():
            i = int(np.flatnonzero(dt <= 0)[0]) + 1
            raise TrajectoryRejected(f"time_from_start must increase strictly: point {i} at {t_pts[i]:.6f} s "
                                     f"follows {t_pts[i - 1]:.6f} s")
        if t_pts[-1] > self.cfg.max_duration:
            raise TrajectoryRejected(f"duration {t_pts[-1]:.1f} s exceeds max_duration {self.cfg.max_duration} s")
        out = []
        for arr, name in zip(arrays, names):
            if arr is None or (hasattr(arr, "__len__") and len(arr) == 0):
                out.append(None)
                continue
            try:
                x = np.asarray(arr, dtype=float)
            except (TypeError, ValueError):
                raise TrajectoryRejected(f"{name}: not numeric") from None
            if x.shape != (len(t_pts), 3):
                raise TrajectoryRejected(f"{name}: expected {len(t_pts)} points x 3 {dim_name}, got shape {x.shape}")
            if not np.isfinite(x).all():
                i = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
                raise TrajectoryRejected(f"{name}: point {i} contains NaN/inf")
            out.append(x)
        if out[0] is None:
            raise TrajectoryRejected("positions missing")
        if out[1] is None and out[2] is not None:
            out[2] = None     # accelerations without velocities: cubic from positions only
        return out

    def _prefix_current(self, snap, t_pts, p, v, a, now, label):
        """JTC semantics: a first point after t = 0 means 'move there from the current state'."""
        p0, v0, a0 = self.reference_state(snap, now)
        t_pts = np.r_[0.0, t_pts]
        p = np.vstack([p0, p])
        v = None if v is None else np.vstack([v0, v])
        a = None if a is None else np.vstack([a0, a])
        return t_pts, p, v, a

    def _end_at_rest(self, ts, X, XD, XDD, speed_end: float, unit: str, a_max):
        """A trajectory must end at rest.  With allow_nonzero_velocity_at_trajectory_end it may
        not: then a jerk-limited stop (ruckig, a_max per axis, jerk 100 a_max) is appended, to be
        validated with the rest.  Returns (ts, X, XD, XDD, note)."""
        c = self.cfg
        tol = c.stopped_velocity_tolerance
        if speed_end <= tol:
            return ts, X, XD, XDD, ""
        if not c.allow_nonzero_velocity_at_trajectory_end:
            raise TrajectoryRejected(f"the last point is not at rest: {speed_end:.4g} {unit} > "
                                     f"constraints.stopped_velocity_tolerance {tol:g} {unit} and "
                                     f"allow_nonzero_velocity_at_trajectory_end is false (the robot would run on "
                                     f"past the validated end)")
        a_max = np.asarray(a_max, float)
        try:
            st = ruckig_stop(X[-1], XD[-1], XDD[-1], a_max, 100.0 * a_max, rate_hz=c.update_rate)
        except ValueError as e:
            raise TrajectoryRejected(f"the last point is not at rest ({speed_end:.4g} {unit}) and no stop could be "
                                     f"appended: {e}") from None
        ts = np.r_[ts, ts[-1] + st.t_pts[1:]]
        note = f" (+ a {st.duration:.3f} s stop from {speed_end:.3g} {unit} at its end)"
        return ts, np.vstack([X, st.p[1:]]), np.vstack([XD, st.v[1:]]), np.vstack([XDD, st.a[1:]]), note

    def cartesian(self, snap: ReferenceSnapshot, t_pts, p, v, a, now: float, label: str, allow_prefix: bool = True,
                  unusable_start_ok: bool = False) -> Reference:
        """A platform trajectory (times from `now`, s; points m, m/s, m/s^2) validated into a Reference."""
        t_pts = np.asarray(t_pts, float)
        c, robot = self.cfg, self.robot
        epoch = snap.epoch
        p, v, a = self._check_points(t_pts, (p, v, a), ("positions", "velocities", "accelerations"), "(x, y, z) m")
        if t_pts[0] > 0 and allow_prefix:
            t_pts, p, v, a = self._prefix_current(snap, t_pts, p, v, a, now, label)
        # the start must continue the current reference (smooth preemption) or, from HOLD, be near
        p_now, v_now, _ = self.reference_state(snap, now)
        d = float(np.linalg.norm(p[0] - p_now))
        v_start = np.zeros(3) if v is None else v[0]
        if d > c.start_tolerance or np.linalg.norm(v_start - v_now) > c.velocity_tolerance:
            if snap.state == HOLD and c.auto_approach and np.linalg.norm(v_start) <= c.velocity_tolerance:
                code, reason = robot.workspace_check(p[0])
                if code:
                    raise TrajectoryRejected(f"start {np.round(p[0], 4).tolist()} m is not usable ({reason})")
                mv = ruckig_move(p_now, np.zeros(3), np.zeros(3), p[0], c.approach_velocity,
                                 c.approach_acceleration, c.approach_jerk, rate_hz=c.dynamics_rate)
                label = f"{label} (after a {mv.duration:.3f} s approach move of {1e3 * d:.1f} mm)"
                vv = np.zeros_like(p) if v is None else v
                aa = np.zeros_like(p) if a is None else a
                t_pts = np.r_[mv.t_pts, mv.t_pts[-1] + t_pts[1:] - t_pts[0] if len(t_pts) > 1 else []]
                p = np.vstack([mv.p, p[1:]]); v = np.vstack([mv.v, vv[1:]]); a = np.vstack([mv.a, aa[1:]])
            else:
                raise TrajectoryRejected(
                    f"start {np.round(p[0], 4).tolist()} m (v {np.round(v_start, 3).tolist()} m/s) is "
                    f"{1e3 * d:.1f} mm / {np.linalg.norm(v_start - v_now):.3f} m/s from the current reference "
                    f"{np.round(p_now, 4).tolist()} m (v {np.round(v_now, 3).tolist()}); tolerance "
                    f"{1e3 * c.start_tolerance:.1f} mm / {c.velocity_tolerance} m/s"
                    + ("" if snap.state == HOLD else " (a moving trajectory is only preempted by one that continues it)"))
        T = float(t_pts[-1] - t_pts[0])
        n = int(round(T * c.update_rate)) + 1
        ts = t_pts[0] + np.arange(n) * c.dt
        P_, V_, A_ = hermite_sample(t_pts, p, v, a, ts)
        sp = np.linalg.norm(V_, axis=1)
        if sp.max() > c.max_cartesian_velocity * (1 + 1e-9):
            k = int(np.argmax(sp))
            raise TrajectoryRejected(f"speed {sp[k]:.2f} m/s at t={ts[k]:.4f} s exceeds {c.max_cartesian_velocity} m/s")
        ac = np.linalg.norm(A_, axis=1)
        if ac.max() > c.max_cartesian_acceleration * (1 + 1e-9):
            k = int(np.argmax(ac))
            raise TrajectoryRejected(f"acceleration {ac[k]:.1f} m/s^2 at t={ts[k]:.4f} s exceeds "
                                     f"{c.max_cartesian_acceleration} m/s^2")
        ts, P_, V_, A_, note = self._end_at_rest(ts, P_, V_, A_, float(sp[-1]), "m/s",
                                                 0.5 * c.max_cartesian_acceleration / math.sqrt(3))
        label += note
        n = len(ts)
        code, legs, _, _ = kin.workspace_check(self.P, P_)
        if unusable_start_ok and code.any():
            # a retreat: samples before the first usable one may be unusable, but IK must exist
            first_ok = int(np.argmax(code == 0)) if (code == 0).any() else n
            pre = code[:first_ok]
            if (pre == REASONS.index("unreachable")).any() or (pre == REASONS.index("not_finite")).any():
                raise TrajectoryRejected("the retreat path starts at a point the legs cannot reach")
            code = code.copy()
            code[:first_ok] = 0
        if code.any():
            k = int(np.flatnonzero(code)[0])
            raise TrajectoryRejected(f"point at t={ts[k]:.4f} s, p={np.round(P_[k], 4).tolist()} m is not usable "
                                     f"({REASONS[code[k]]}; {np.count_nonzero(code)} of {n} samples)")
        qdd, qd, _ = kin.joint_accelerations(self.P, P_, V_, A_, legs)
        q = legs.theta1
        self._check_joint_limits(ts, qd, qdd)
        # predicted feedforward at the dynamics rate: one batch call
        sl = slice(0, n, c.decimation)
        tau = dyn.inverse_dynamics(self.P, P_[sl], V_[sl], A_[sl]).tau
        peak = self._check_torque(ts[sl], tau)
        return Reference(now, q, qd, qdd, P_, V_, A_, label=label, peak_tau=peak,
                         after_tracking=snap.state == TRACKING, epoch=epoch,
                         continues=snap.ref if snap.state == TRACKING else None)

    def joint(self, snap: ReferenceSnapshot, t_pts, q, qd, qdd, now: float, label: str) -> Reference:
        """A joint trajectory (rad, rad/s, rad/s^2, times from `now`, its start) validated into a
        Reference.  It starts from the reference as it will be at `now` (JTC: a first point after
        t = 0 is reached from there).  While tracking, a first point at t = 0 away from the moving
        reference (a client's snapshot of a state the reference has left: MoveIt replanning) is
        replaced by the reference at the start, so the preemption continues it without a jump;
        the rest of the trajectory is validated as sent."""
        t_pts = np.asarray(t_pts, float)
        c = self.cfg
        epoch = snap.epoch
        q, qd, qdd = self._check_points(t_pts, (q, qd, qdd), ("positions", "velocities", "accelerations"), "joints rad")
        q_now, qd_now, qdd_now = self.reference_joint_state(snap, now)
        moving = snap.state == TRACKING
        if t_pts[0] > 0:
            t_pts = np.r_[0.0, t_pts]
            q = np.vstack([q_now, q])
            qd = None if qd is None else np.vstack([qd_now, qd])
            qdd = None if qdd is None else np.vstack([qdd_now, qdd])
        off = float(np.abs(q[0] - q_now).max())
        if off > c.start_tolerance / self.P.l1:
            if not (moving and len(t_pts) > 1):
                raise TrajectoryRejected(f"start {np.round(q[0], 4).tolist()} rad is {off:.4f} rad from the current "
                                         f"reference {np.round(q_now, 4).tolist()} rad")
            q = q.copy()
            q[0] = q_now
            label += f" (its first point, {off:.3f} rad from the moving reference, taken from the reference)"
        if moving and len(t_pts) > 1:
            t_pts, q, qd, qdd, note = self._blend_from(t_pts, q, qd, qdd, q_now, qd_now, qdd_now)
            label += note
        T = float(t_pts[-1] - t_pts[0])
        n = int(round(T * c.update_rate)) + 1
        ts = t_pts[0] + np.arange(n) * c.dt
        Q, QD, QDD = hermite_sample(t_pts, q, qd, qdd, ts)
        ts, Q, QD, QDD, note = self._end_at_rest(
            ts, Q, QD, QDD, float(np.abs(QD[-1]).max()), "rad/s",
            0.5 * self.joint_acceleration_limits())
        label += note
        n = len(ts)
        lo, hi = self.P.theta_min, self.P.theta_max
        bad = ((Q < lo) | (Q > hi)).any(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise TrajectoryRejected(f"joint angles {np.round(Q[k], 4).tolist()} rad at t={ts[k]:.4f} s leave the "
                                     f"limits [{lo:.3f}, {hi:.3f}] rad")
        P_, ok = kin.forward_kinematics(self.P, Q)
        code, *_ = kin.workspace_check(self.P, np.where(ok[:, None], P_, np.nan))
        if code.any():
            k = int(np.flatnonzero(code)[0])
            raise TrajectoryRejected(f"joint point at t={ts[k]:.4f} s maps to a non-usable platform point "
                                     f"({REASONS[code[k]]})")
        self._check_joint_limits(ts, QD, QDD)
        sl = slice(0, n, c.decimation)
        js = dyn.joint_space_terms(self.P, Q[sl], QD[sl])
        tau = np.einsum("nij,nj->ni", js.M, QDD[sl]) + js.h
        peak = self._check_torque(ts[sl], tau)
        return Reference(now, Q, QD, QDD, label=label, peak_tau=peak, after_tracking=moving, epoch=epoch,
                         continues=snap.ref if moving else None)

    def _blend_from(self, t_pts, q, qd, qdd, q_now, qd_now, qdd_now):
        """A preemption's way from the moving reference (q_now, qd_now, qdd_now at its start) to
        its next point: a jerk-limited blend (ruckig; the speed limits, BLEND_ACCELERATION_SHARE of
        the acceleration limits - the drives' torque, not the joints, binds first - jerk 100 x that)
        in place of the first segment, taking at least its time; when the reference moves too
        fast to get there in that time, the rest of the trajectory starts that much later (said).
        A cubic through points without rates would overshoot a fast start by radians."""
        qd = catmull_rom_rates(t_pts, q) if qd is None else qd
        v_lim = self._limits(self.cfg.max_joint_velocity, self.P.max_velocity)
        a_lim = BLEND_ACCELERATION_SHARE * self.joint_acceleration_limits()
        target_a = np.zeros(3) if qdd is None else qdd[1]
        try:
            b = ruckig_blend(q_now, qd_now, qdd_now, q[1], qd[1], target_a, v_lim, a_lim, 100.0 * a_lim,
                             t_pts[1] - t_pts[0], rate_hz=self.cfg.update_rate)
        except ValueError as e:
            raise TrajectoryRejected(f"no blend from the moving reference to the first point: {e}") from None
        late = b.t_pts[-1] - (t_pts[1] - t_pts[0])
        rest = slice(2, None)
        t_new = np.r_[b.t_pts, t_pts[rest] - t_pts[0] + late]
        q_new, qd_new = np.vstack([b.p, q[rest]]), np.vstack([b.v, qd[rest]])
        qdd_new = None if qdd is None else np.vstack([b.a, qdd[rest]])
        note = f" (from the moving reference, {1e3 * late:.0f} ms later than sent)" if late > 1e-4 else ""
        return t_new, q_new, qd_new, qdd_new, note

    def joint_acceleration_limits(self) -> np.ndarray:
        """rad/s^2 per joint: joint_limits.*.max_acceleration, at most the robot's."""
        return self._limits(self.cfg.max_joint_acceleration, self.P.max_acceleration)

    def _limits(self, given, robot_value):
        return np.full(3, robot_value) if given is None else np.minimum(np.asarray(given, float), robot_value)

    def _check_joint_limits(self, ts, qd, qdd):
        P, c = self.P, self.cfg
        for arr, lim, what, unit in ((qd, self._limits(c.max_joint_velocity, P.max_velocity), "speed", "rad/s"),
                                     (qdd, self._limits(c.max_joint_acceleration, P.max_acceleration),
                                      "acceleration", "rad/s^2")):
            over = np.abs(arr) / lim
            if over.max() > 1.0:
                k, j = np.unravel_index(np.argmax(over), arr.shape)
                raise TrajectoryRejected(f"joint {j + 1} {what} {arr[k, j]:.2f} {unit} at t={ts[k]:.4f} s exceeds "
                                         f"the limit {lim[j]:g} {unit}")

    def _check_torque(self, ts, tau):
        c = self.cfg
        lim = c.torque_margin * self._limits(c.max_joint_effort, min(c.torque_limit, self.P.drive_torque_limit))
        peak = np.abs(tau).max(axis=0)
        over = np.abs(tau) / lim
        if over.max() > 1.0:
            k, j = np.unravel_index(np.argmax(over), tau.shape)
            raise TrajectoryRejected(f"predicted feedforward torque {tau[k, j]:.2f} N m on joint {j + 1} at "
                                     f"t={ts[k]:.4f} s exceeds {lim[j]:.1f} N m ({100 * c.torque_margin:.0f} % "
                                     f"of the drive limit)")
        return peak
