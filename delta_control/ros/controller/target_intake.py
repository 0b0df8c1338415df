"""How targets reach the controller: ``~/cartesian_trajectory``, ``~/joint_trajectory`` and
``~/goal``, validated on the executor thread and posted to the loop, which starts them.

    subscription (bytes) -> point count within max_points? -> the newest waits (coalesced)
      -> 5 ms timer: deserialise, check frame / joint names / header.stamp -> admission
      (control/admission.py) against the loop's snapshot, planned for the start time ->
      posted: ControllerLoop.hand_over (the newest wins) -> the tick starts it in the period of
      its start time (ControllerCore.install: the late-start rule, and the reference it
      continues still running)

Nothing here waits for the loop or reads more of it than its snapshot and latest sample.  A burst
of messages must not hold the GIL away from the 5 kHz loop one validation after another:
callbacks keep only the newest target, and the timer runs only while one waits.
"""
from __future__ import annotations

from ...control.admission import TrajectoryRejected
from ..plumbing import rclpy_tools
from ..plumbing.msgs import cartesian_trajectory_arrays, joint_trajectory_arrays
from .status import StatusEvent


# the loop installs a posted reference within a period or two; the lead must outlast that too
_HANDOVER_MARGIN = 0.005          # s


class TargetIntake:
    def __init__(self, node, loop, reporter, base_frame_id: str):
        """reporter: the StatusReporter (it counts what is refused here); base_frame_id: the
        prefixed base frame a target's header.frame_id may name."""
        from geometry_msgs.msg import PointStamped
        from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory
        self.loop, self.reporter, self.base_frame_id = loop, reporter, base_frame_id
        self.log = node.get_logger()
        self._inbox = None
        # trajectories arrive as bytes: the point count is read first, and only a message within
        # max_points is deserialised (rclpy's deserialisation costs ~30 ms per 1000 points)
        node.create_subscription(MultiDOFJointTrajectory, "~/cartesian_trajectory",
                                 lambda b: self._receive_raw(self._on_cartesian, MultiDOFJointTrajectory,
                                                             "cartesian trajectory", b), 100, raw=True)
        node.create_subscription(JointTrajectory, "~/joint_trajectory",
                                 lambda b: self._receive_raw(self._on_joint, JointTrajectory, "joint trajectory", b),
                                 100, raw=True)
        node.create_subscription(PointStamped, "~/goal", lambda m: self._receive(self._on_goal, m), 100)
        # the timer runs only while a target waits (a timer that wakes the executor 200 times a
        # second cost its thread ~20 % of a core here, and the loop its GIL time)
        self._timer = rclpy_tools.steady_timer(node, 0.005, self._validate_newest)
        self._timer.cancel()

    @property
    def shell(self):
        return self.loop.snap.shell

    def say(self, reason: str, event: StatusEvent) -> None:
        """A line on ~/status, in order with the loop's transitions (posted to it)."""
        status = self.loop.status
        self.loop.post(lambda: status.queue(reason, event))

    # ------------------------------------------------------------ arrival (executor thread)
    def _receive(self, handler, msg):
        if self._inbox is not None:
            self.reporter.superseded += 1
            self.say(f"target superseded by a newer one before validation ({self.reporter.superseded} so far)",
                     StatusEvent.SUPERSEDED)
        self._inbox = (handler, msg, self.loop.snap.epoch)
        if self._timer.is_canceled():
            self._timer.reset()

    def _receive_raw(self, handler, msg_type, what, data: bytes):
        """Bytes of a trajectory: count its points before anything is deserialised."""
        from ..plumbing.wire import trajectory_point_count
        try:
            n = trajectory_point_count(data)
        except ValueError as e:
            self.reject(what, f"malformed message: {e}")
            return
        lim = self.shell.max_points
        if n > lim:
            self.reject(what, f"{n} points exceed max_points {lim} (not read: deserialising it would stall "
                              f"the node); sample the trajectory more sparsely - points are interpolated")
            return
        self._receive(lambda b: self._deserialize_then(handler, msg_type, what, b), data)

    def _deserialize_then(self, handler, msg_type, what, data):
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, msg_type)
        except Exception as e:
            self.reject(what, f"cannot deserialise: {type(e).__name__}: {e}")
            return
        handler(msg)

    def _validate_newest(self):
        self._timer.cancel()
        item, self._inbox = self._inbox, None
        if item is None:
            return
        handler, msg, epoch = item
        if epoch != self.loop.snap.epoch:
            self.say("a target received before the controller was last enabled, reset, disabled or faulted was "
                     "dropped (resend it)", StatusEvent.REJECTED)
            return
        handler(msg)

    # ------------------------------------------------------------ validation (executor thread)
    def reject(self, what, msg):
        self.reporter.rejected += 1
        self.log.error(f"{what} rejected: {msg}; robot keeps {self.loop.snap.state}")
        self.say(f"{what} rejected: {msg}", StatusEvent.REJECTED)

    def now(self) -> float:
        """The controller's clock: the newest feedback's sim time."""
        latest = self.loop.latest
        return latest.now if latest is not None else 0.0

    def start_time(self, header, lead: float | None = None) -> float:
        """Controller (sim) time at which the trajectory starts: now + start_lead (or `lead`), or
        the header.stamp if that is later (stamps are on the controller's clock: the servo's sim
        time).  A stamp further than max_start_delay from that clock is rejected: it is on
        another clock (wall time?) or a mistake, and the robot would wait for it silently."""
        now = self.now()
        t = now + (self.shell.start_lead if lead is None else lead)
        st = 0.0 if header is None else header.stamp.sec + header.stamp.nanosec * 1e-9
        if st == 0:
            return t
        lim = self.shell.max_start_delay
        if abs(st - now) > lim:
            raise TrajectoryRejected(
                f"header.stamp {st:.3f} s is {st - now:+.3f} s from the controller's clock ({now:.3f} s, "
                f"the servo's sim time); more than max_start_delay {lim:g} s apart - a stamp on another clock? "
                "Send 0 to start now")
        return max(t, st)

    def admit_in_time(self, header, plan):
        """plan(start) -> Reference, with start from `header` (start_time).  A preemption that
        starts "now" (header.stamp 0) must reach the loop before its splice point goes by, or
        the late-start rule refuses it: on a loaded host the validation can outlast start_lead.
        Then it is planned again from a fresh snapshot with a lead longer by twice what the
        validation took (at most twice; the stamped and the HOLD cases never need it)."""
        lead = self.shell.start_lead
        stamped = header is not None and (header.stamp.sec or header.stamp.nanosec)
        for attempt in range(3):
            t_begin = self.now()
            ref = plan(self.start_time(header, lead))
            took = self.now() - t_begin
            if stamped or not ref.after_tracking or self.now() + _HANDOVER_MARGIN < ref.t0 or attempt == 2:
                return ref
            longer = lead + 2.0 * took + _HANDOVER_MARGIN
            self.log.warning(f"{ref.label}: its validation took {1e3 * took:.1f} ms of a {1e3 * lead:.1f} ms start "
                             f"lead; planned again from the newest reference with {1e3 * longer:.1f} ms")
            lead = longer
        return ref

    def check_frame(self, header) -> None:
        if header.frame_id not in ("", self.shell.base_frame, self.base_frame_id):
            raise TrajectoryRejected(f"header.frame_id {header.frame_id!r} is not the base frame "
                                     f"{self.base_frame_id!r}")

    def admit(self, check: str, *args):
        """One of admission's checks ('cartesian', 'joint', 'goal') against the loop's snapshot
        of this instant, with the configuration in force; raises TrajectoryRejected."""
        snap = self.loop.snap
        return getattr(snap.admission, check)(snap.reference, *args)

    def _prepare(self, what, fn):
        try:
            ref = fn()
        except TrajectoryRejected as e:
            self.reject(what, str(e))
            return
        except Exception as e:            # a malformed message must not kill the node
            self.reject(what, f"{type(e).__name__}: {e}")
            return
        self.hand_over(ref)
        delay = max(0.0, ref.t0 - self.now())
        self.log.info(f"{what} accepted: {ref.label}, {(ref.n - 1) / self.loop.snap.cfg.update_rate:.3f} s, "
                      f"starts in {1e3 * delay:.1f} ms")
        if delay > self.shell.start_lead + 1e-3:     # a wait nobody would otherwise see
            self.say(f"{what} accepted: starts at t={ref.t0:.3f} s of sim time, in {delay:.3f} s "
                     "(its header.stamp)", StatusEvent.NOTICE)

    def hand_over(self, ref) -> None:
        loop = self.loop
        loop.post(lambda: loop.hand_over(ref))

    def _on_cartesian(self, msg):
        def fn():
            if self.shell.loop_mode == "lockstep" and self.loop.latest is None:
                raise TrajectoryRejected("no feedback yet")
            self.check_frame(msg.header)
            if list(msg.joint_names) != [self.shell.platform_joint]:
                raise TrajectoryRejected(f"joint_names must be [{self.shell.platform_joint!r}] (the platform, "
                                         f"platform_joint), got {list(msg.joint_names)}")
            t, p, v, a = cartesian_trajectory_arrays(msg)
            return self.admit_in_time(msg.header, lambda start: self.admit(
                "cartesian", t, p, v, a, start, f"cartesian trajectory ({len(t)} points)"))
        self._prepare("cartesian trajectory", fn)

    def _on_joint(self, msg):
        def fn():
            t, q, qd, qdd = joint_trajectory_arrays(msg, self.loop.snap.robot.params.joint_names)     # names checked first
            return self.admit_in_time(msg.header, lambda start: self.admit(
                "joint", t, q, qd, qdd, start, f"joint trajectory ({len(t)} points)"))
        self._prepare("joint trajectory", fn)

    def _on_goal(self, msg):
        def fn():
            self.check_frame(msg.header)
            return self.admit_in_time(None, lambda start: self.admit("goal", [msg.point.x, msg.point.y, msg.point.z],
                                                                     start))
        self._prepare("goal", fn)
