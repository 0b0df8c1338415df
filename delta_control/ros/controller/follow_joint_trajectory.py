"""``~/follow_joint_trajectory`` (control_msgs/action/FollowJointTrajectory), as
joint_trajectory_controller serves it, for MoveIt, rqt's trajectory controller and scripts.

  goal       rejected (JTC's goal callback, before anything reads its points) while the controller
             is not active, over max_points or max_duration, or with a point's effort field;
             otherwise accepted, then validated like ~/joint_trajectory against the loop's
             snapshot, planned for its start time, and aborted with JTC's error codes if it fails:
             INVALID_JOINTS (names), OLD_HEADER_TIMESTAMP (it would end before now), INVALID_GOAL
             (anything else admission refuses: limits, workspace, ...), the reason in error_string
  tolerances the goal's path_tolerance / goal_tolerance (position, velocity, acceleration per
             joint) and goal_time_tolerance, by JTC's rules (control/tolerances.py)
  feedback   desired (with accelerations) / actual / error, each with the time from the
             trajectory's start, at action_monitor_rate from acceptance to the result (sim time)
  result     SUCCESSFUL (goal reached within the goal tolerances), PATH_TOLERANCE_VIOLATED (it
             stopped on its path, holding), GOAL_TOLERANCE_VIOLATED; a FAULT aborts it with the
             reason; a deactivate with JTC's INVALID_GOAL "Current goal cancelled during
             deactivate transition."
  cancel     a controlled stop on the path, then HOLD; the goal ends canceled
  preemption a new valid goal replaces the running one, which ends ABORTED with jazzy JTC's
             INVALID_GOAL "Current goal preempted by new incoming action."; an invalid one is
             aborted and the running one goes on

Nothing here waits for the loop: the goal is posted to it, a cancel too, and the outcome is read
from the loop's snapshot and its events (refused / dropped) at action_monitor_rate.
"""
from __future__ import annotations

import threading
from dataclasses import replace

from ...control.admission import TrajectoryRejected
from ...control.tolerances import default_tolerances, goal_tolerances, within_window
from ...shared.states import HOLD, STOPPING, TRACKING, TrajectoryResult
from ..plumbing.msgs import joint_trajectory_arrays, sec_nsec
from ..plumbing.rclpy_tools import steady_timer


PREEMPTED = "Current goal preempted by new incoming action."             # jazzy JTC's words
DEACTIVATED = "Current goal cancelled during deactivate transition."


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
        self.monitor_rate = monitor_rate
        self._timer = steady_timer(node, 1.0 / monitor_rate, self._monitor)
        self._timer.cancel()                # runs only while a goal does

    def destroy(self) -> None:
        self.server.destroy()

    def deactivating(self) -> None:
        """The controller is being deactivated (executor, before its stop): every goal ends as
        JTC ends it, ABORTED with INVALID_GOAL and its words."""
        for run in list(self.goals.values()):
            run.finish("abort", self.Action.Result.INVALID_GOAL, DEACTIVATED)

    # ------------------------------------------------------------ rclpy's callbacks (executor thread)
    def _on_goal(self, goal):
        """JTC's goal callback: a goal it cannot run is rejected here, before anything reads its
        points (the loop never hears of it).  Not active; more than max_points points or longer
        than max_duration; a point with an effort field (JTC: "Trajectories with effort fields
        are currently not supported." - on an effort interface the torque is the controller's)."""
        why = self._refusal(goal)
        if why:
            self.log.warn(f"follow_joint_trajectory: goal rejected: {why}")
            return self._Goal.REJECT
        return self._Goal.ACCEPT

    def _refusal(self, goal) -> str:
        if not self.lifecycle.active:
            return "the controller is not active"
        snap, points = self.loop.snap, goal.trajectory.points
        if len(points) > snap.shell.max_points:
            return f"{len(points)} points exceed max_points {snap.shell.max_points} (not read)"
        if points:
            end = points[-1].time_from_start
            if end.sec + end.nanosec * 1e-9 > snap.cfg.max_duration:
                return (f"its last point at {end.sec + end.nanosec * 1e-9:.1f} s exceeds max_duration "
                        f"{snap.cfg.max_duration:g} s (not read)")
        if any(p.effort for p in points):
            return "Trajectories with effort fields are currently not supported."
        return ""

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
            other.finish("abort", R.INVALID_GOAL, PREEMPTED)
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
        gt, defaults = goal.goal_time_tolerance, default_tolerances(snap.cfg)
        tolerances, why = goal_tolerances(
            defaults, names,
            [(t.name, t.position, t.velocity, t.acceleration) for t in goal.path_tolerance],
            [(t.name, t.position, t.velocity, t.acceleration) for t in goal.goal_tolerance],
            gt.sec + gt.nanosec * 1e-9)
        if why:                              # JTC: logged, and the parameters' tolerances used
            self.log.error(f"follow_joint_trajectory: {why}")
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
            ref = self.intake.admit_in_time(traj.header, lambda start: self.intake.admit(
                "joint", t, q, qd, qdd, start, f"follow_joint_trajectory goal ({len(t)} points)"))
        except TrajectoryRejected as e:
            raise _Refused(R.INVALID_GOAL, str(e)) from None
        except Exception as e:               # a malformed goal must not kill the node
            raise _Refused(R.INVALID_GOAL, f"{type(e).__name__}: {e}") from None
        # MoveIt's execution window: the result (at the latest at the goal-time window's end, then
        # up to 1.5 monitor periods) within scaling x duration + margin of the goal's sending - one
        # monitor period before its receipt here, for its way in (a 0.2 s goal in lockstep, where
        # the executor's wall-clock latencies take 2-3 x as much sim time: its result came 0.69-0.73 s
        # after the sending against a window of 0.72 with 1.5 periods in all)
        scaling, margin = snap.shell.execution_window
        end = ref.t0 + (ref.n - 1) / snap.cfg.update_rate
        gt = within_window(tolerances.goal_time, now, float(t[-1]), end, scaling, margin,
                           2.5 / self.monitor_rate)
        if gt != tolerances.goal_time:
            self.log.info(f"follow_joint_trajectory: goal time {gt:.3f} s (of {tolerances.goal_time:g} s): the "
                          f"result within {scaling:g} x {float(t[-1]):.3f} s + {margin:g} s of the goal's receipt")
            tolerances = replace(tolerances, goal_time=gt)
        ref.tolerances = None if tolerances == defaults else tolerances   # None: the parameters' (their names)
        ref.tag = tag
        return ref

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
            self._feedback(run)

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

    def _feedback(self, run) -> None:
        """JTC's feedback, from acceptance to the result: desired (with the reference's
        accelerations), actual and error, each with the time from the trajectory's start (0 before
        it starts), stamped with sim time.  (The drives report no acceleration: actual and error
        carry none.)"""
        from builtin_interfaces.msg import Duration, Time
        from trajectory_msgs.msg import JointTrajectoryPoint
        latest = self.loop.latest
        if latest is None or latest.q_des is None or run.outcome is not None:
            return
        f = self.Action.Feedback()
        f.joint_names = list(self.loop.snap.robot.params.joint_names)
        sec, nsec = sec_nsec(latest.now)
        f.header.stamp = Time(sec=sec, nanosec=nsec)
        el = max(0, int(round((latest.now - run.ref.t0) * 1e9)))
        since = Duration(sec=el // 1_000_000_000, nanosec=el % 1_000_000_000)
        q, v, qd, vd, ad = latest.q, latest.v, latest.q_des, latest.v_des, latest.a_des
        f.desired = JointTrajectoryPoint(positions=list(qd), velocities=list(vd),
                                         accelerations=[float(x) for x in ad], time_from_start=since)
        f.actual = JointTrajectoryPoint(positions=list(q), velocities=list(v), time_from_start=since)
        f.error = JointTrajectoryPoint(positions=[a - b for a, b in zip(qd, q)],
                                       velocities=[a - b for a, b in zip(vd, v)], time_from_start=since)
        run.handle.publish_feedback(f)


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
        self._lock = threading.Lock()      # the monitor and a deactivate may end it at once

    def finish(self, outcome: str, code: int, text: str) -> None:
        with self._lock:
            if self.outcome is not None:
                return
            self.outcome = outcome
        self.done.set_result((outcome, code, text))
