"""joint_trajectory_controller's execution constraints (its tolerances.hpp), apart from the tick:
path tolerances while a trajectory runs (a violation aborts it: it stops on its path) and goal
tolerances after its end (reported once as SUCCESSFUL or GOAL_TOLERANCE_VIOLATED)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..model.kinematics import WorkspaceError
from ..shared.states import TrajectoryResult


class MeasuredPlatform:
    """FK of the measured joints, once per feedback (the 1 kHz checks of supervision and
    constraints and the shell's ~/platform share it)."""

    def __init__(self, fast):
        self.fast = fast
        self._q, self._p = None, None

    def point(self, q):
        """m, the platform point for joints q (rad), or None where FK has no solution."""
        if q is not self._q:
            try:
                self._p = self.fast.fk(*q)
            except (WorkspaceError, ValueError, ZeroDivisionError):
                self._p = None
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
    """After a trajectory's end: is its last point reached (JTC's goal tolerances and
    stopped_velocity_tolerance), and within goal_time?  Checked at dynamics_rate in HOLD."""
    t_end: float                        # s, controller time of the trajectory's end
    label: str
    p_goal: tuple | None = None         # m, a Cartesian trajectory's last point
    joint_tolerance: tuple | None = None   # rad per joint (None: constraints.<joint>.goal)
    goal_time: float | None = None      # s (None: constraints.goal_time)
    q_prev: tuple | None = None         # the measured position at the previous check (speed over 1 ms)
    t_prev: float = 0.0


class Constraints:
    def __init__(self, joint_names):
        self.names = joint_names
        self.goal: GoalCheck | None = None
        self.slot = -1                  # the 1 kHz slot of the last Cartesian / goal check
        self.aborted = 0                # trajectories aborted by a path tolerance
        self.goals_reached = 0
        self.goals_missed = 0

    def path_violation(self, cfg, ref, k: int, q, qr, slot: int, distance) -> str:
        """'' or why the trajectory must abort: constraints.<joint>.trajectory every tick (unrolled:
        ~1 us), constraints.cartesian.trajectory at dynamics_rate."""
        tol = ref.path_tolerance or cfg.joint_trajectory_tolerance
        t0, t1, t2 = tol
        if (t0 and abs(qr[0] - q[0]) > t0) or (t1 and abs(qr[1] - q[1]) > t1) or (t2 and abs(qr[2] - q[2]) > t2):
            names = self.names
            j = next(j for j in (0, 1, 2) if tol[j] and abs(qr[j] - q[j]) > tol[j])
            return (f"{names[j]} {abs(qr[j] - q[j]):.4f} rad from its reference "
                    f"(constraints.{names[j]}.trajectory {tol[j]:g} rad)")
        if ref.p is not None and cfg.cartesian_trajectory_tolerance and slot != self.slot:
            self.slot = slot
            d = distance(q, ref.p[k])
            if d > cfg.cartesian_trajectory_tolerance:
                return (f"platform {1e3 * d:.2f} mm from the path (constraints.cartesian."
                        f"trajectory {1e3 * cfg.cartesian_trajectory_tolerance:g} mm)")
        return ""

    def check_goal(self, cfg, now: float, q, q_goal, slot: int, distance):
        """JTC's goal check, once per slot while a goal is pending: every joint within
        constraints.<joint>.goal of the last point, the platform within constraints.cartesian.goal
        (Cartesian trajectories) and every joint's speed over the last check period within
        stopped_velocity_tolerance.  (TrajectoryResult, reason) once it is decided, else None."""
        g = self.goal
        if g is None or slot == self.slot:
            return None
        self.slot = slot
        q = tuple(q)
        if g.q_prev is None:
            g.q_prev, g.t_prev = q, now
            return None
        dt = now - g.t_prev
        speed = max(abs(a - b) for a, b in zip(q, g.q_prev)) / dt if dt > 0 else math.inf
        g.q_prev, g.t_prev = q, now
        names, jg = self.names, g.joint_tolerance or cfg.joint_goal_tolerance
        goal_time = cfg.goal_time if g.goal_time is None else g.goal_time
        misses = [f"{names[j]} {abs(q_goal[j] - q[j]):.4f} rad from its goal (constraints.{names[j]}.goal "
                  f"{jg[j]:g} rad)" for j in (0, 1, 2) if jg[j] and abs(q_goal[j] - q[j]) > jg[j]]
        d = None
        if g.p_goal is not None and cfg.cartesian_goal_tolerance:
            d = distance(q, g.p_goal)
            if d > cfg.cartesian_goal_tolerance:
                misses.append(f"platform {1e3 * d:.3f} mm from its goal (constraints.cartesian.goal "
                              f"{1e3 * cfg.cartesian_goal_tolerance:g} mm)")
        if speed > cfg.stopped_velocity_tolerance:
            misses.append(f"joints moving at {speed:.4f} rad/s (constraints.stopped_velocity_tolerance "
                          f"{cfg.stopped_velocity_tolerance:g} rad/s)")
        late = now - g.t_end
        if not misses:
            self.goals_reached += 1
            err = max(abs(a - b) for a, b in zip(q_goal, q))
            out = (TrajectoryResult.SUCCESSFUL,
                   f"trajectory finished: goal reached {1e3 * late:.1f} ms after its end (joint error "
                   f"{err:.2g} rad" + ("" if d is None else f", platform {1e3 * d:.3f} mm") + "); holding")
        elif goal_time and late > goal_time:
            self.goals_missed += 1
            out = (TrajectoryResult.GOAL_TOLERANCE_VIOLATED,
                   f"trajectory finished, goal not reached within constraints.goal_time {goal_time:g} s: "
                   + "; ".join(misses) + "; holding its last point")
        else:
            return None
        self.goal = None
        return out
