"""joint_trajectory_controller's execution constraints (its tolerances.hpp), apart from the tick:
path tolerances while a trajectory runs (a violation aborts it: it stops on its path) and goal
tolerances after its end (reported once as SUCCESSFUL or GOAL_TOLERANCE_VIOLATED).

Per joint, as JTC: position, velocity and acceleration (0: not checked), for the path and for
the goal.  The parameters give the defaults - path positions constraints.<joint>.trajectory,
goal positions constraints.<joint>.goal, goal velocities constraints.stopped_velocity_tolerance,
the rest 0, goal time constraints.goal_time (0: no limit) - and a FollowJointTrajectory goal's
own tolerances override them (:func:`goal_tolerances`: > 0 the goal's, 0 the default, -1 not
checked; anything else, or a joint that is not the controller's, is logged and the defaults are
used).  The errors are the reference's minus the measured: positions and velocities as the
drives report them, accelerations as the change of the reported velocity over one 1 kHz slot
(the drives report no acceleration)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..model.kinematics import WorkspaceError
from ..shared.states import TrajectoryResult

ZERO3 = (0.0, 0.0, 0.0)
ERASE = -1.0                        # JointTolerance.msg: -1 erases the tolerance (not checked)
FLOAT_EPS = 1.1920928955078125e-07   # std::numeric_limits<float>::epsilon(), JTC's test for -1


@dataclass(frozen=True)
class StateTolerances:
    """One state's tolerances per joint (0: not checked)."""
    position: tuple = ZERO3             # rad
    velocity: tuple = ZERO3             # rad/s
    acceleration: tuple = ZERO3         # rad/s^2

    @property
    def checks_velocity(self) -> bool:
        return any(self.velocity)

    @property
    def checks_acceleration(self) -> bool:
        return any(self.acceleration)


@dataclass(frozen=True)
class SegmentTolerances:
    path: StateTolerances               # while the trajectory runs
    goal: StateTolerances               # at its end
    goal_time: float                    # s after the end to meet `goal` (0: no limit)


def default_tolerances(cfg) -> SegmentTolerances:
    """The parameters' tolerances (JTC's get_segment_tolerances)."""
    return SegmentTolerances(StateTolerances(tuple(cfg.joint_trajectory_tolerance)),
                             StateTolerances(tuple(cfg.joint_goal_tolerance), (cfg.stopped_velocity_tolerance,) * 3),
                             cfg.goal_time)


def _resolve(default: float, given: float) -> float | None:
    """JointTolerance.msg's rule for one value: > 0 given, -1 erased (0), 0 the default; None: invalid."""
    if given > 0.0:
        return float(given)
    if abs(given - ERASE) < FLOAT_EPS:
        return 0.0
    if given < 0.0 or not math.isfinite(given):
        return None
    return default


def goal_tolerances(defaults: SegmentTolerances, names, path, goal, goal_time: float) -> tuple[SegmentTolerances, str]:
    """A goal's tolerances over the defaults (JTC's get_segment_tolerances for a goal).  path and
    goal: (joint name, position, velocity, acceleration) each; goal_time s.  Returns (the
    tolerances, '') or (the defaults, what was wrong) - JTC logs that and uses the defaults."""
    gt = _resolve(defaults.goal_time, goal_time)
    if gt is None:
        return defaults, f"illegal goal_time_tolerance {goal_time:g} s; using the default tolerances"
    out = {}
    for what, given, base in (("path_tolerance", path, defaults.path), ("goal_tolerance", goal, defaults.goal)):
        cols = [list(base.position), list(base.velocity), list(base.acceleration)]
        for name, *vals in given:
            if name not in names:
                return defaults, f"joint {name!r} in goal.{what} does not exist; using the default tolerances"
            j = names.index(name)
            for col, field_name, val in zip(cols, ("position", "velocity", "acceleration"), vals):
                r = _resolve(col[j], float(val))
                if r is None:
                    return defaults, (f"joint {name!r} in goal.{what} has an invalid {field_name} tolerance "
                                      f"{val:g}; using the default tolerances")
                col[j] = r
        out[what] = StateTolerances(*(tuple(c) for c in cols))
    return SegmentTolerances(out["path_tolerance"], out["goal_tolerance"], gt), ""


def within_window(goal_time: float, received: float, goal_duration: float, end: float, scaling: float,
                  margin: float, latency: float) -> float:
    """The goal-time window (s; 0: no limit) cut so that the result - at the latest the
    reference's `end` + the goal time, then `latency` to the client - comes within the client's
    execution window, scaling x goal_duration + margin from `received` (MoveIt's trajectory
    execution manager cancels after it).  scaling 0: no window.  A start so late that no goal
    time is left gets one check (1 us: decided at the first check after the end)."""
    if scaling <= 0.0:
        return goal_time
    room = max(1e-6, received + scaling * goal_duration + margin - latency - end)
    return room if goal_time <= 0.0 else min(goal_time, room)


def platform_point(fast, q):
    """m, the platform point for joints q (rad) by the model's FK kernel `fast`, or None where FK
    has no solution (any thread)."""
    try:
        return fast.fk(*q)
    except (WorkspaceError, ValueError, ZeroDivisionError):
        return None


class MeasuredPlatform:
    """FK of the measured joints, once per feedback (the 1 kHz checks of supervision and
    constraints and the shell's ~/platform share it)."""

    def __init__(self, fast):
        self.fast = fast
        self._q, self._p = None, None

    def point(self, q):
        """m, the platform point for joints q (rad), or None where FK has no solution."""
        if q is not self._q:
            self._p = platform_point(self.fast, q)
            self._q = q
        return self._p

    def distance(self, q, p_ref) -> float:
        """m, measured platform (FK of q) to p_ref; inf where FK has no solution."""
        p = self.point(q)
        if p is None:
            return math.inf
        return math.sqrt((p[0] - p_ref[0]) ** 2 + (p[1] - p_ref[1]) ** 2 + (p[2] - p_ref[2]) ** 2)


@dataclass
class GoalCheck:
    """After a trajectory's end: is its last point reached (the goal tolerances), and within
    goal_time?  Checked at dynamics_rate in HOLD."""
    t_end: float                        # s, controller time of the trajectory's end
    label: str
    p_goal: tuple | None = None         # m, a Cartesian trajectory's last point
    tolerances: SegmentTolerances | None = None   # a goal's own (None: the parameters')
    q_prev: tuple | None = None         # the measured position at the previous check (speed over 1 ms)
    v_prev: tuple | None = None         # the measured velocity there (acceleration over 1 ms)
    t_prev: float = 0.0


class Constraints:
    def __init__(self, joint_names):
        self.names = joint_names
        self.goal: GoalCheck | None = None
        self.slot = -1                  # the 1 kHz slot of the last Cartesian / acceleration / goal check
        self.aborted = 0                # trajectories aborted by a path tolerance
        self.goals_reached = 0
        self.goals_missed = 0
        self._cfg = self._defaults = None
        self._v_slot = None             # (t, v) at the last 1 kHz slot while tracking: the measured acceleration

    def defaults(self, cfg) -> SegmentTolerances:
        """The parameters' tolerances for this configuration (made once per configuration)."""
        if cfg is not self._cfg:
            self._cfg, self._defaults = cfg, default_tolerances(cfg)
        return self._defaults

    def _miss(self, what: str, unit: str, err, tol, j: int, source: str) -> str:
        return f"{self.names[j]} {what} {abs(err):.4g} {unit} from its reference ({source} {tol:g} {unit})"

    def path_violation(self, cfg, ref, k: int, q, v, qr, vr, now: float, slot: int, distance) -> str:
        """'' or why the trajectory must abort: the path's position and velocity tolerances every
        tick (unrolled: ~1 us), its acceleration tolerances and constraints.cartesian.trajectory at
        dynamics_rate."""
        tol = ref.tolerances.path if ref.tolerances is not None else self.defaults(cfg).path
        src = "path_tolerance" if ref.tolerances is not None else None
        t0, t1, t2 = tol.position
        if (t0 and abs(qr[0] - q[0]) > t0) or (t1 and abs(qr[1] - q[1]) > t1) or (t2 and abs(qr[2] - q[2]) > t2):
            j = next(j for j in (0, 1, 2) if tol.position[j] and abs(qr[j] - q[j]) > tol.position[j])
            return self._miss("position", "rad", qr[j] - q[j], tol.position[j], j,
                              src or f"constraints.{self.names[j]}.trajectory")
        if tol.checks_velocity:
            for j in (0, 1, 2):
                if tol.velocity[j] and abs(vr[j] - v[j]) > tol.velocity[j]:
                    return self._miss("velocity", "rad/s", vr[j] - v[j], tol.velocity[j], j, "path_tolerance")
        if slot == self.slot:
            return ""
        self.slot = slot
        if tol.checks_acceleration:
            prev, self._v_slot = self._v_slot, (now, tuple(v))
            if prev is not None and 0 < now - prev[0] <= 1.5 / cfg.dynamics_rate:   # (consecutive slots)
                ar = ref.qdd[k]
                for j in (0, 1, 2):
                    err = ar[j] - (v[j] - prev[1][j]) / (now - prev[0])
                    if tol.acceleration[j] and abs(err) > tol.acceleration[j]:
                        return self._miss("acceleration", "rad/s^2", err, tol.acceleration[j], j, "path_tolerance")
        if ref.p is not None and cfg.cartesian_trajectory_tolerance:
            d = distance(q, ref.p[k])
            if d > cfg.cartesian_trajectory_tolerance:
                return (f"platform {1e3 * d:.2f} mm from the path (constraints.cartesian."
                        f"trajectory {1e3 * cfg.cartesian_trajectory_tolerance:g} mm)")
        return ""

    def check_goal(self, cfg, now: float, q, v, q_goal, slot: int, distance):
        """JTC's goal check, once per slot while a goal is pending: every joint within its goal
        position tolerance of the last point, its speed over the last check period within its goal
        velocity tolerance (constraints.stopped_velocity_tolerance by default), its acceleration
        within its goal acceleration tolerance, and the platform within constraints.cartesian.goal
        (Cartesian trajectories).  (TrajectoryResult, reason) once it is decided, else None."""
        g = self.goal
        if g is None or slot == self.slot:
            return None
        self.slot = slot
        q, v = tuple(q), tuple(v)
        if g.q_prev is None:
            g.q_prev, g.v_prev, g.t_prev = q, v, now
            return None
        dt = now - g.t_prev
        speed = [abs(a - b) / dt if dt > 0 else math.inf for a, b in zip(q, g.q_prev)]
        accel = [abs(a - b) / dt if dt > 0 else math.inf for a, b in zip(v, g.v_prev)]
        g.q_prev, g.v_prev, g.t_prev = q, v, now
        own = g.tolerances is not None
        tol = g.tolerances or self.defaults(cfg)
        gp, gv, ga = tol.goal.position, tol.goal.velocity, tol.goal.acceleration
        names = self.names
        misses = [f"{names[j]} {abs(q_goal[j] - q[j]):.4f} rad from its goal ("
                  + ("goal_tolerance" if own else f"constraints.{names[j]}.goal") + f" {gp[j]:g} rad)"
                  for j in (0, 1, 2) if gp[j] and abs(q_goal[j] - q[j]) > gp[j]]
        misses += [f"{names[j]} moving at {speed[j]:.4f} rad/s ("
                   + ("goal_tolerance" if own else "constraints.stopped_velocity_tolerance") + f" {gv[j]:g} rad/s)"
                   for j in (0, 1, 2) if gv[j] and speed[j] > gv[j]]
        misses += [f"{names[j]} accelerating at {accel[j]:.4f} rad/s^2 (goal_tolerance {ga[j]:g} rad/s^2)"
                   for j in (0, 1, 2) if ga[j] and accel[j] > ga[j]]
        d = None
        if g.p_goal is not None and cfg.cartesian_goal_tolerance:
            d = distance(q, g.p_goal)
            if d > cfg.cartesian_goal_tolerance:
                misses.append(f"platform {1e3 * d:.3f} mm from its goal (constraints.cartesian.goal "
                              f"{1e3 * cfg.cartesian_goal_tolerance:g} mm)")
        late, goal_time = now - g.t_end, tol.goal_time
        if not misses:
            self.goals_reached += 1
            err = max(abs(a - b) for a, b in zip(q_goal, q))
            out = (TrajectoryResult.SUCCESSFUL,
                   f"trajectory finished: goal reached {1e3 * late:.1f} ms after its end (joint error "
                   f"{err:.2g} rad" + ("" if d is None else f", platform {1e3 * d:.3f} mm") + "); holding")
        elif goal_time and late > goal_time:
            self.goals_missed += 1
            out = (TrajectoryResult.GOAL_TOLERANCE_VIOLATED,
                   f"trajectory finished, goal not reached within "
                   + ("goal_time_tolerance" if own else "constraints.goal_time") + f" {goal_time:g} s: "
                   + "; ".join(misses) + "; holding its last point")
        else:
            return None
        self.goal = None
        return out
