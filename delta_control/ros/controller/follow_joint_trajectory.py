"""``~/follow_joint_trajectory`` (control_msgs/action/FollowJointTrajectory), as
joint_trajectory_controller serves it, for MoveIt, rqt's trajectory controller and scripts.

  goal       rejected while the controller is not active (as JTC); otherwise accepted, then
             validated like ~/joint_trajectory against the loop's snapshot, planned for its start
             time, and aborted with JTC's error codes if it fails: INVALID_JOINTS (names),
             OLD_HEADER_TIMESTAMP (it would end before now), INVALID_GOAL (anything else
             admission refuses: limits, workspace, ...), with the reason in error_string
  tolerances the goal's path_tolerance / goal_tolerance positions (rad, per joint; 0: the
             parameter, -1: not checked) and goal_time_tolerance (0: constraints.goal_time)
             override the parameters for this trajectory
  feedback   desired / actual / error at action_monitor_rate, stamped with sim time
  result     SUCCESSFUL (goal reached within the goal tolerances), PATH_TOLERANCE_VIOLATED (it
             stopped on its path, holding), GOAL_TOLERANCE_VIOLATED; a FAULT or a preemption
             by another trajectory aborts the goal with the reason
  cancel     a controlled stop on the path, then HOLD; the goal ends canceled
  preemption a new valid goal replaces the running one, which ends with JTC's INVALID_GOAL
             "Current goal cancelled due to new incoming action." (status ABORTED: rclpy ends a
             goal CANCELED only when its client asked); an invalid one is aborted and the running
             one goes on

Nothing here waits for the loop: the goal is posted to it, a cancel too, and the outcome is read
from the loop's snapshot and its events (refused / dropped) at action_monitor_rate.
"""
from __future__ import annotations

from ...control.admission import TrajectoryRejected
from ...shared.states import HOLD, STOPPING, TRACKING, TrajectoryResult
from ..plumbing.msgs import joint_trajectory_arrays
from ..plumbing.rclpy_tools import steady_timer


class FollowJointTrajectoryServer:
    def __init__(self, node, loop, intake, lifecycle, monitor_rate: float):
        from control_msgs.action import FollowJointTrajectory
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        self.loop, self.intake, self.lifecycle, self.log = loop, intake, lifecycle, node.get_logger()
        self.Action = FollowJointTrajectory
        self._Goal, self._Cancel = GoalResponse, CancelResponse
        self.server = ActionServer(node, FollowJointTrajectory, "~/follow_joint_trajectory",
                                   execute_callback=self._execute, goal_callback=self._on_goal,
                                   cancel_callback=self._on_cancel)
        self.goals: dict = {}               # goal id -> _Running
        self._timer = steady_timer(node, 1.0 / monitor_rate, self._monitor)
        self._timer.cancel()                # runs only while a goal does

    def destroy(self) -> None:
        self.server.destroy()

    # ------------------------------------------------------------ rclpy's callbacks (executor thread)
    def _on_goal(self, goal):
        if not self.lifecycle.active:
            self.log.warn("follow_joint_trajectory: goal rejected: the controller is not active")
            return self._Goal.REJECT
        return self._Goal.ACCEPT

    def _on_cancel(self, goal_handle):
        return self._Cancel.ACCEPT

    async def _execute(self, goal_handle):
        from rclpy.task import Future
        R = self.Action.Result
        run = _Running(goal_handle, Future())
        try:
            run.ref = self._validate(goal_handle.request, bytes(goal_handle.goal_id.uuid))
        except _Refused as e:
            self.log.error(f"follow_joint_trajectory: goal aborted: {e.text}")
            goal_handle.abort()
            return R(error_code=e.code, error_string=e.text)
        for other in list(self.goals.values()):          # JTC: the new goal preempts the running one (with
            # JTC's code and words; ABORTED: rclpy ends a goal CANCELED only after its client asked)
            other.finish("abort", R.INVALID_GOAL, "Current goal cancelled due to new incoming action.")
        self.goals[run.ref.tag] = run
        self.intake.hand_over(run.ref)
        if self._timer.is_canceled():
            self._timer.reset()
        self.log.info(f"follow_joint_trajectory: goal accepted: {run.ref.label}")
        outcome, code, text = await run.done
        getattr(goal_handle, {"succeed": "succeed", "abort": "abort", "canceled": "canceled"}[outcome])()
        return R(error_code=code, error_string=text)

    # ------------------------------------------------------------ validation
    def _validate(self, goal, tag: bytes):
        R, snap = self.Action.Result, self.loop.snap
        names = list(snap.robot.params.joint_names)
        traj = goal.trajectory
        if goal.multi_dof_trajectory.points or goal.multi_dof_trajectory.joint_names:
            raise _Refused(R.INVALID_GOAL, "multi_dof_trajectory is not served here: send the platform's path "
                                           "on ~/cartesian_trajectory")
        if sorted(traj.joint_names) != sorted(names):
            raise _Refused(R.INVALID_JOINTS, f"joint_names {list(traj.joint_names)} do not match the controller's "
                                             f"joints {names}")
        path_tol = self._tolerances(goal.path_tolerance, snap.cfg.joint_trajectory_tolerance, names, "path_tolerance")
        goal_tol = self._tolerances(goal.goal_tolerance, snap.cfg.joint_goal_tolerance, names, "goal_tolerance")
        gt = goal.goal_time_tolerance.sec + goal.goal_time_tolerance.nanosec * 1e-9
        if not traj.points:
            raise _Refused(R.INVALID_GOAL, "the trajectory has no points")
        st = traj.header.stamp.sec + traj.header.stamp.nanosec * 1e-9
        last = traj.points[-1].time_from_start
        now = self.intake.now()
        if st and st + last.sec + last.nanosec * 1e-9 < now:
            raise _Refused(R.OLD_HEADER_TIMESTAMP, f"header.stamp {st:.3f} s + the last point's time_from_start "
                                                   f"ends before the controller's clock ({now:.3f} s, sim time)")
        try:
            t, q, qd, qdd = joint_trajectory_arrays(traj, names)
            start = self.intake.start_time(traj.header)
            ref = self.intake.admit("joint", t, q, qd, qdd, start, f"follow_joint_trajectory goal ({len(t)} points)")
        except TrajectoryRejected as e:
            raise _Refused(R.INVALID_GOAL, str(e)) from None
        except Exception as e:               # a malformed goal must not kill the node
            raise _Refused(R.INVALID_GOAL, f"{type(e).__name__}: {e}") from None
        ref.path_tolerance, ref.goal_tolerance, ref.tag = path_tol, goal_tol, tag
        ref.goal_time = gt if gt > 0 else None
        return ref

    def _tolerances(self, given, defaults, names, what) -> tuple:
        """JointTolerance[] -> rad per joint: > 0 the goal's, 0 the parameter's, -1 not checked."""
        out = list(defaults)
        for jt in given:
            if jt.name not in names:
                raise _Refused(self.Action.Result.INVALID_JOINTS, f"{what} names joint {jt.name!r}, not one of {names}")
            if jt.position < 0:
                out[names.index(jt.name)] = 0.0
            elif jt.position > 0:
                out[names.index(jt.name)] = float(jt.position)
        return tuple(out)

    # ------------------------------------------------------------ execution (executor thread, action_monitor_rate)
    def _monitor(self) -> None:
        events = self.loop.events
        while events:                                    # the loop's word on goals it did not start
            kind, tag, text = events.popleft()
            run = self.goals.get(tag)
            if run is not None and not run.started:
                R = self.Action.Result
                run.finish("canceled" if run.cancel_sent else "abort", R.SUCCESSFUL if run.cancel_sent
                           else R.INVALID_GOAL, text)
        if not self.goals:
            self._timer.cancel()
            return
        for tag, run in list(self.goals.items()):
            if run.outcome is not None:
                self.goals.pop(tag, None)
                continue
            self._step(run)

    def _step(self, run) -> None:
        R, loop = self.Action.Result, self.loop
        snap, tag = loop.snap, run.ref.tag
        if run.handle.is_cancel_requested and not run.cancel_sent:
            run.cancel_sent = True
            loop.post(lambda: loop.cancel(tag, "canceled by its action client"))
            return
        if snap.result_tag != tag:                       # not started yet (waiting or refused), or replaced
            if run.started:
                run.finish("abort", R.INVALID_GOAL, f"preempted by another trajectory ({snap.reason})")
            elif snap.pending_tag != tag and snap.state not in (HOLD, TRACKING):
                run.finish("abort", R.INVALID_GOAL, f"not started: controller {snap.state}: {snap.reason}")
            return
        run.started = True
        res = snap.result
        if res is not None:
            code = {TrajectoryResult.SUCCESSFUL: R.SUCCESSFUL, TrajectoryResult.CANCELED: R.SUCCESSFUL,
                    TrajectoryResult.GOAL_TOLERANCE_VIOLATED: R.GOAL_TOLERANCE_VIOLATED}.get(res, R.PATH_TOLERANCE_VIOLATED)
            outcome = {TrajectoryResult.SUCCESSFUL: "succeed", TrajectoryResult.CANCELED: "canceled"}.get(res, "abort")
            run.finish(outcome, code, snap.reason)
        elif snap.state not in (HOLD, TRACKING) and not (snap.state == STOPPING and snap.ref_tag == tag):
            run.finish("abort", R.PATH_TOLERANCE_VIOLATED, f"controller {snap.state}: {snap.reason}")
        elif snap.state == TRACKING:
            run.handle.publish_feedback(self._feedback(snap))

    def _feedback(self, snap):
        from builtin_interfaces.msg import Time
        from trajectory_msgs.msg import JointTrajectoryPoint
        latest = self.loop.latest
        f = self.Action.Feedback()
        f.joint_names = list(snap.robot.params.joint_names)
        if latest is None:
            return f
        ns = int(round(latest.now * 1e9))
        f.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        if latest.q_des is not None:
            q, v, qd, vd = latest.q, latest.v, latest.q_des, latest.v_des
            f.desired = JointTrajectoryPoint(positions=list(qd), velocities=list(vd))
            f.actual = JointTrajectoryPoint(positions=list(q), velocities=list(v))
            f.error = JointTrajectoryPoint(positions=[a - b for a, b in zip(qd, q)],
                                           velocities=[a - b for a, b in zip(vd, v)])
        return f


class _Refused(Exception):
    def __init__(self, code: int, text: str):
        super().__init__(text)
        self.code, self.text = code, text


class _Running:
    """One accepted goal: its handle, its Reference, and the future its coroutine awaits."""

    def __init__(self, handle, done):
        self.handle, self.done = handle, done
        self.ref = None
        self.started = self.cancel_sent = False
        self.outcome = None

    def finish(self, outcome: str, code: int, text: str) -> None:
        if self.outcome is None:
            self.outcome = outcome
            self.done.set_result((outcome, code, text))
