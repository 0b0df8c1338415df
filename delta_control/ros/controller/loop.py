"""The controller's update, the same for both servo links: one tick of the core per feedback,
the queued operations of the executor thread between two ticks, the one hand-off slot for a new
trajectory, and the 1 kHz state topics.

Who calls it: the servo's loop thread in this process (:meth:`ControllerLoop.cycle`, servo_link
in_process) or the controller's own feedback thread (ros/topic_link.py, servo_link topics).
"""
from __future__ import annotations

import collections
import queue
import threading
import time

import numpy as np

from ...shared.states import COMMANDING, FAULT, HOLD, IDLE, STOPPING, TRACKING, DriveReport
from .status import StatusEvent


class LoopTimeout(RuntimeError):
    """The loop thread did not run an operation in time (nothing ran)."""


class ControllerLoop:
    """The loop thread's objects: the core, the newest feedback, the controller time (the
    newest feedback's sim time), the drives' newest report, the pending target and the loop's
    own statistics.  The executor thread reaches them through :meth:`run_op` only."""

    def __init__(self, node, robot, settings, out):
        """settings: (ControllerConfig, NodeSettings, LoopOptions); out(pub, bytes) publishes
        (at once, or through the in-process outbox)."""
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from sensor_msgs.msg import JointState

        from ...control.core import ControllerCore
        from ..plumbing import qos
        from ..plumbing import names
        from ..plumbing.wire import JointStateLayout, StampedVector3Layout
        cfg, self.shell, self.opts = settings
        self.robot, self.P = robot, robot.params
        self.core = ControllerCore(robot, cfg)
        self.out = out
        self.status = None                 # the StatusReporter (set by the node)
        self.link = None                   # TopicLink or InProcessLink (set by the node)
        self.drives = None                 # the drives' client (set by the node)
        # lifecycle publishers: the state topics go out while the node is active only
        self.js_pub = node.create_lifecycle_publisher(JointState, names.JOINT_STATES, qos.STATE)
        self.ref_pub = node.create_lifecycle_publisher(JointState, "~/reference", qos.STATE)
        self.plat_pub = node.create_lifecycle_publisher(PointStamped, "~/platform", qos.STATE)
        self.pdes_pub = node.create_lifecycle_publisher(PointStamped, "~/platform_desired", qos.STATE)
        self.err_pub = node.create_lifecycle_publisher(Vector3Stamped, "~/tracking_error", qos.STATE)
        self.frame_prefix = names.frame_prefix(node, self.shell.frame_prefix)      # e.g. 'robot1/'
        self.base_frame_id = self.frame_prefix + self.shell.base_frame
        self.active = False                # set while the lifecycle node is active (the outbox's bytes too)
        self.js_layout = JointStateLayout(self.P.joint_names)
        self.point_layout = StampedVector3Layout(PointStamped, self.base_frame_id)
        self.vector_layout = StampedVector3Layout(Vector3Stamped, self.base_frame_id)
        # what goes out at controller_state_rate (ros/controller_state.py, ros/robot_model.py): each
        # encode(sec, nsec, q, v) -> [(publisher, bytes)], on its own period of the slot
        self.slow: list = []
        rate = self.shell.controller_state_rate
        self.slow_decimation = max(1, int(round(self.cfg.update_rate / rate))) if rate > 0 else 0
        self.ops: queue.Queue = queue.Queue()
        self.stopped = threading.Event()
        self.pending = None                # the one hand-off slot: a validated Reference waiting for its start
        self.last_refused = None           # (Reference, why) the tick refused to start last
        self.fb = None                     # (q, v, stamp_s)
        self.now = 0.0                     # controller time = the newest feedback's stamp (sim time)
        self.sim_stamp = Time()
        self.drive_report = DriveReport()
        self.fb_count = self.commands = self.resent = 0
        self.tick_us = collections.deque(maxlen=20000)
        self.ff_us = collections.deque(maxlen=5000)
        self.answer_us = collections.deque(maxlen=20000)   # feedback taken -> command published
        self.ff_updates = 0                # 1 kHz feedforward evaluations while TRACKING
        self.tracking_wall = 0.0           # s of wall time spent TRACKING
        self._track_prev = None
        self.first_cmd_wall = None
        self.last_fb_wall = -1e9           # monotonic time of the newest feedback (any, republished too)
        self.fault_wall_time = 0.0
        self._cycle_stamp = -1.0
        self._published_stamp = -1.0
        self._last_state = self.core.state
        self._last_reason = self.core.reason
        self._drives_off_sent = False      # the drives asked off for the core's wants_drives_off

    @property
    def cfg(self):
        return self.core.cfg

    # ------------------------------------------------------------ the executor thread's way in
    def run_op(self, fn, timeout: float = 2.0):
        """Run fn on the loop thread between two ticks and return its result; LoopTimeout when
        the loop does not take it within timeout (then it never runs)."""
        done, box, lock = threading.Event(), {}, threading.Lock()

        def op():
            with lock:
                if box.get("gave_up"):
                    return
                box["taken"] = True
            box["r"] = fn()
            done.set()
        self.ops.put(op)
        if not done.wait(timeout):
            with lock:
                if not box.get("taken"):
                    box["gave_up"] = True
                    raise LoopTimeout(f"the controller's loop did not answer within {timeout:g} s")
            done.wait()                  # taken just now: its result is on its way
        return box["r"]

    def hand_over(self, ref) -> None:
        """A validated Reference for the loop (executor thread): the newest wins; the tick starts
        it at its t0 (ControllerCore.install holds the late-start rule)."""
        self.pending = ref

    # ------------------------------------------------------------ between two ticks (loop thread)
    def service_ops(self) -> None:
        self.link.refresh()               # first: an op (enable) must see the newest report
        r = self.drive_report
        if r is not self.core.drives:
            self.core.set_drives(r)
        while not self.ops.empty():       # empty() first: no exception raised and caught per tick
            self.ops.get_nowait()()
        ref = self.pending
        if ref is not None and ref.t0 <= self.now + 0.5 * self.cfg.dt:
            self.pending = None
            ok, msg = self.core.install(ref, self.now)
            if not ok:
                self.last_refused = (ref, msg)
                self.status.queue(msg, StatusEvent.REJECTED)

    def after_core(self) -> None:
        """After every core call: every transition reaches ~/status; leaving motion drops the
        pending target; commanding the drives off is an action taken now."""
        st, why = self.core.state, self.core.reason
        if why is not self._last_reason or st != self._last_state:
            self._last_reason = why
            self.status.transition(st, why, self.now, self.core.result)
        if st != self._last_state:
            if st in (FAULT, STOPPING):
                self.pending = None
            if st in (FAULT, IDLE):
                self.link.unbind()            # the next activate binds again
            if (st == FAULT and self._last_state != STOPPING) or (st == STOPPING and why.endswith("(FAULT)")):
                self.fault_wall_time = time.time()        # for measured detection times (bench)
            self._last_state = st
        if self.core.wants_drives_off != self._drives_off_sent:
            self._drives_off_sent = self.core.wants_drives_off
            if self._drives_off_sent:        # torque off + brakes; their own watchdog brakes too if this is lost
                self.status.note(self.drives.disable_now())

    def request_stop(self, why: str, then) -> None:
        """A controlled stop from the loop thread (a source conflict while commanding)."""
        if self.core.state in COMMANDING and self.fb is not None:
            q, v, _ = self.fb
            self.core.request_stop(self.now, q, v, why, then)
            self.after_core()

    def fault(self, why: str) -> None:
        self.core.fault(why)
        self.after_core()

    # ------------------------------------------------------------ one tick
    def tick_at(self, stamp: float, q, v):
        """One tick at the feedback's sim time, after the queued operations: the torque or None."""
        self.now = stamp
        ns = int(round(stamp * 1e9))
        self.sim_stamp.sec, self.sim_stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self.service_ops()
        t0 = time.perf_counter_ns()
        tracking = self.core.state == TRACKING
        tau = self.core.tick(stamp, q, v, stamp)
        self.after_core()
        if tracking:
            self.ff_updates += self.core.did_ff
            w = time.monotonic()
            if self._track_prev is not None and w - self._track_prev < 0.1:
                self.tracking_wall += w - self._track_prev
            self._track_prev = w
        else:
            self._track_prev = None
        dt = (time.perf_counter_ns() - t0) / 1e3
        self.tick_us.append(dt)
        if self.core.did_ff:
            self.ff_us.append(dt)
        return tau

    def cycle(self, stamp: float, q, v):
        """servo_link in_process: the servo's loop thread calls this every period with the
        drives' report of the state sampled now (sim time `stamp`, q rad, v rad/s) and applies
        the returned torque (or nothing: None) in the period that follows."""
        now_w = time.monotonic()
        if stamp < self._cycle_stamp - 0.5 * self.cfg.dt:
            self.clock_restarted(self._cycle_stamp, stamp)
            self._published_stamp = -1.0
        self._cycle_stamp = stamp
        self.fb, self.last_fb_wall = (q, v, stamp), now_w
        self.fb_count += 1
        tau = self.tick_at(stamp, q, v)
        if tau is not None:
            self.commands += 1
            if self.first_cmd_wall is None:
                self.first_cmd_wall = now_w
        if stamp != self._published_stamp:     # (lockstep, nobody commanding: time stands still)
            self._published_stamp = stamp
            self.publish_due(stamp)
        return tau

    def clock_restarted(self, old: float, new: float) -> None:
        """The servo's sim time went back (a new servo, or its sim rebuilt): a target waiting on
        the old clock is dropped and said so (it would wait, or start at once)."""
        dropped, self.pending = self.pending, None
        self.status.note(f"servo clock restarted ({old:.4f} s -> {new:.4f} s)")
        if dropped is not None:
            self.status.queue(f"the servo's clock restarted ({old:.3f} s -> {new:.3f} s): the waiting target "
                              "stamped on the old clock was dropped (resend it)", StatusEvent.REJECTED)

    # ------------------------------------------------------------ the 1 kHz state topics
    def publish_due(self, stamp: float) -> None:
        """The three state groups go out once per state period, on different periods when it is
        at least 3 long (spreading the publish cost), all at once otherwise; the slow ones
        (controller_state_rate) on periods 3, 4, ... of their slot."""
        if not self.active:
            return
        tick = int(round(stamp * self.cfg.update_rate))
        dec = self.shell.state_decimation
        k = tick % dec if dec > 1 else 0
        if dec >= 3:
            if k < 3:
                self._publish_states(k)
        elif k == 0:
            for phase in range(3):
                self._publish_states(phase)
        if self.slow_decimation and self.fb is not None:
            j = tick % self.slow_decimation - 3
            if 0 <= j < len(self.slow) or (self.slow_decimation <= 3 and j == -3):
                fb, out = self.fb, self.out
                for enc in (self.slow[j:j + 1] if j >= 0 else self.slow):
                    for pub, data in enc(self.sim_stamp.sec, self.sim_stamp.nanosec, fb[0], fb[1]):
                        out(pub, data)

    def _publish_states(self, phase: int):
        core, fb = self.core, self.fb
        if fb is None:
            return
        # the feedback's sim time: one clock in every bag; bytes from templates (bench: about half
        # the cost of a message publish)
        sec, nsec = self.sim_stamp.sec, self.sim_stamp.nanosec
        out = self.out
        moving = core.state in (HOLD, TRACKING, STOPPING)
        if phase == 2:
            out(self.js_pub, self.js_layout.encode(sec, nsec, fb[0], fb[1], core.last_tau))
        elif phase == 1 and core.last_des[0] is not None and moving:
            out(self.ref_pub, self.js_layout.encode(sec, nsec, core.last_des[0], core.last_des[1], core.feedforward.ff))
        elif phase == 0:            # the first period of the 1 kHz slot: FK shared with the core's check
            p = core.platform.point(fb[0])
            if p is None:
                return
            x, y, z = p
            out(self.plat_pub, self.point_layout.encode(sec, nsec, x, y, z))
            d = core.desired_cartesian(self.now) if moving else None
            if d is not None:
                px, py, pz = (float(c) for c in d[0])
                out(self.pdes_pub, self.point_layout.encode(sec, nsec, px, py, pz))
                out(self.err_pub, self.vector_layout.encode(sec, nsec, px - x, py - y, pz - z))

    def sim_time_msg(self):
        """The sim time of the newest feedback, the clock of every stamp the controller sends
        (read here instead of a /clock subscription: at 100 Hz its callbacks cost the executor
        thread ~13 % of a core on this host, and the loop the GIL meanwhile)."""
        from builtin_interfaces.msg import Time
        return Time(sec=self.sim_stamp.sec, nanosec=self.sim_stamp.nanosec)

    def statistics(self) -> dict:
        """Rates per wall-clock second (PID: commands since the first one; feedforward: updates
        per second of TRACKING), the answer latency (feedback taken -> command published) and
        the core's own tick time."""
        out = {}
        if self.first_cmd_wall is not None:
            span = time.monotonic() - self.first_cmd_wall
            out["pid_rate_hz"] = self.commands / span if span > 0 else 0.0
        if self.tracking_wall > 0:
            out["ff_rate_hz"] = self.ff_updates / self.tracking_wall
        for key, buf in (("answer", self.answer_us), ("core_tick", self.tick_us), ("ff_tick", self.ff_us)):
            a = np.array(buf)
            if len(a):
                out[f"{key}_p50_us"], out[f"{key}_p99_us"] = float(np.percentile(a, 50)), float(np.percentile(a, 99))
        out["foreign_feedback_ignored"] = self.link.foreign_feedback
        return out
