"""The controller's loop, the same for both servo links: it owns the controller core and everything
a tick reads.  One tick of the core per feedback; between two ticks it runs what other threads
posted (targets, cancels, parameter changes, drive and lifecycle operations) and starts a pending
reference in the period of its start time.  What it does leaves through its outputs: the
snapshot and the latest sample (snapshot.py: what the executor reads), the status lines
(status.py's StatusOut, through the outbox), the state topics (state_topics.py) and events for
the action server.

Who calls it: the servo's loop thread in this process (:meth:`ControllerLoop.cycle`, servo_link
in_process) or the controller's own feedback thread (topic_link.py, servo_link topics).
"""
from __future__ import annotations

import collections
import threading
import time

from ..plumbing.msgs import sec_nsec
from ...control.rt_loop import OpQueue
from ...shared.states import COMMANDING, FAULT, IDLE, STOPPING, TRACKING, DriveReport
from .snapshot import ControllerSnapshot, Latest
from .status import StatusEvent


class LoopTimeout(RuntimeError):
    """The loop thread did not run an operation in time (nothing ran)."""


class ControllerLoop:
    """The loop thread's objects: the core, the newest feedback and the controller time (its sim
    time), the drives' newest report, the pending reference, the loop's own statistics."""

    def __init__(self, robot, settings, status_out):
        """settings: (ControllerConfig, NodeSettings, LoopOptions); status_out: StatusOut (the
        loop publishes ~/status and ~/state through it)."""
        from builtin_interfaces.msg import Time

        from ...control.core import ControllerCore
        cfg, self.shell, self.opts = settings
        self.robot, self.P = robot, robot.params
        self.core = ControllerCore(robot, cfg)
        self.status = status_out
        self.link = None                   # TopicLink or InProcessLink (set by the node)
        self.drives = None                 # the drives' client (set by the node)
        self.topics = None                 # StateTopics (set by the node)
        self.active = False                # the lifecycle node is active (posted by its transitions)
        self.ops = OpQueue()              # (its put wakes a steady run: composed.py)
        self.stopped = threading.Event()
        self.pending = None                # the one hand-off slot: a validated Reference waiting for its start
        self.deferred = None               # (cfg, shell, robot) of a parameter change waiting for the trajectory's end
        self.events: collections.deque = collections.deque()   # (kind, tag, text) for the action server
        self.log_lines: collections.deque = collections.deque()    # the core's events, for the executor's log
        self.fb = None                     # (q, v, stamp_s)
        self.now = 0.0                     # controller time = the newest feedback's stamp (sim time)
        self.sim_stamp = Time()
        self.drive_report = DriveReport()
        self.fb_count = self.commands = self.resent = 0
        # statistics, append-only (read by /diagnostics as copies)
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
        self._snap_key = None
        self.snap: ControllerSnapshot | None = None
        self.latest: Latest | None = None
        self.publish_snapshot()

    @property
    def cfg(self):
        return self.core.cfg

    # ------------------------------------------------------------ other threads' way in
    def post(self, fn) -> None:
        """Run fn on the loop thread between two ticks (never waits)."""
        self.ops.put(fn)

    def call(self, fn, timeout: float = 2.0):
        """Run fn on the loop thread between two ticks and return its result; LoopTimeout when
        the loop does not take it within timeout (then it never runs).  For lifecycle transitions,
        which may wait (their own callback group); no other callback does."""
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

    # ------------------------------------------------------------ loop-side operations (posted)
    def hand_over(self, ref) -> None:
        """A validated Reference: the newest wins; the tick starts it in the period of its t0
        (ControllerCore.install holds the late-start rule and the check that the reference it
        was planned to continue still runs)."""
        old, self.pending = self.pending, ref
        if old is not None and old.tag is not None:
            self.events.append(("dropped", old.tag, f"replaced before it started by {ref.label}"))
        self.publish_snapshot()

    def cancel(self, tag, why: str) -> None:
        """Cancel the reference of `tag`: waiting -> dropped; running -> a stop on its path."""
        if self.pending is not None and self.pending.tag == tag:
            self.pending = None
            self.events.append(("dropped", tag, "canceled before it started"))
            self.publish_snapshot()
        elif self.core.ref is not None and self.core.ref.tag == tag:
            self.core.cancel(self.now, why)
            self.after_core()

    def reconfigure(self, cfg, shell, robot, what_waits: str) -> None:
        """Live parameters (validated by the node): applied now, or - a mode or payload change
        while TRACKING - at the trajectory's end (said on ~/status)."""
        if self.core.state == TRACKING and (cfg.mode != self.core.cfg.mode or robot is not None):
            self.deferred = (cfg, shell, robot)
            self.status.queue(f"{what_waits}: applied when the running trajectory ends", StatusEvent.NOTICE)
            return
        self._apply(cfg, shell, robot)

    def _apply(self, cfg, shell, robot) -> None:
        self.core.reconfigure(cfg)
        if robot is not None:
            self.core.set_robot(robot)
            self.robot, self.P = robot, robot.params
        self.shell = shell
        self.publish_snapshot(force=True)

    # ------------------------------------------------------------ the published view
    def publish_snapshot(self, force: bool = False) -> None:
        """A new ControllerSnapshot when what it shows has changed (cheap to check each tick)."""
        c = self.core
        pend = self.pending
        key = (c.state, c.reason, c.epoch, c.result, c.result_tag, c.ref, self.drive_report, pend, c.cfg, c.robot,
               self.shell)
        if not force and self._snap_key is not None and all(a is b for a, b in zip(key, self._snap_key)):
            return
        self._snap_key = key
        ref = c.ref
        k = c.constraints
        self.snap = ControllerSnapshot(
            state=c.state, reason=c.reason, epoch=c.epoch, result=c.result, result_tag=c.result_tag,
            ref_tag=None if ref is None else ref.tag, ref_label="" if ref is None else ref.label,
            pending_tag=None if pend is None else pend.tag, drives=self.drive_report, reference=c.snapshot(),
            admission=c.admission, cfg=c.cfg, shell=self.shell, robot=c.robot, accepted=c.accepted,
            rejected=c.rejected,
            aborted=k.aborted, goals_reached=k.goals_reached, goals_missed=k.goals_missed)

    # ------------------------------------------------------------ between two ticks (loop thread)
    def service_ops(self) -> None:
        self.link.refresh(urgent=not self.ops.empty())   # first: an op (enable) must see the newest report
        r = self.drive_report
        if r is not self.core.drives:
            self.core.set_drives(r)
            self.publish_snapshot()
        ops = self.ops
        while not ops.empty():            # empty() first: no exception raised and caught per tick
            ops.get_nowait()()
        ref = self.pending
        if ref is not None and ref.t0 <= self.now + 0.5 * self.cfg.dt:
            self.pending = None
            ok, msg = self.core.install(ref, self.now)
            if not ok:
                self.status.queue(msg, StatusEvent.REJECTED)
                if ref.tag is not None:
                    self.events.append(("refused", ref.tag, msg))
            self.after_core()

    def after_core(self) -> None:
        """After every core call: every transition reaches ~/status; leaving motion drops the
        pending target; commanding the drives off is an action taken now; a deferred parameter
        change applies once the trajectory is over."""
        core = self.core
        st, why = core.state, core.reason
        if core.events:
            self.log_lines.extend(core.events)
            core.events.clear()
        if why is not self._last_reason or st != self._last_state:
            self._last_reason = why
            self.status.transition(st, why, self.now, core.result)
        if st != self._last_state:
            if st in (FAULT, STOPPING) and self.pending is not None:
                dropped, self.pending = self.pending, None
                if dropped.tag is not None:
                    self.events.append(("dropped", dropped.tag, f"not started: controller {st}: {why}"))
            if st in (FAULT, IDLE):
                self.link.unbind()            # the next activate binds again
            if (st == FAULT and self._last_state != STOPPING) or (st == STOPPING and why.endswith("(FAULT)")):
                self.fault_wall_time = time.time()        # for measured detection times (bench)
            if self.deferred is not None and st != TRACKING:
                deferred, self.deferred = self.deferred, None
                self._apply(*deferred)
            self._last_state = st
        if core.wants_drives_off != self._drives_off_sent:
            self._drives_off_sent = core.wants_drives_off
            if self._drives_off_sent:        # torque off + brakes; their own watchdog brakes too if this is lost
                self.status.note(self.drives.disable_now())
        self.publish_snapshot()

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
        self.sim_stamp.sec, self.sim_stamp.nanosec = sec_nsec(stamp)
        self.service_ops()
        t0 = time.perf_counter_ns()
        core = self.core
        tracking = core.state == TRACKING
        tau = core.tick(stamp, q, v, stamp)
        if core.state != self._last_state or core.reason is not self._last_reason or core.events:
            self.after_core()
        self._count_tracking(tracking, core.command.did_ff)
        des = core.command.last_des
        cmd = core.command
        self.latest = Latest(stamp, q, v, self.last_fb_wall, des[0], des[1], cmd.last_acc, cmd.last_tau,
                             cmd.pid.integral_peak)
        dt = (time.perf_counter_ns() - t0) / 1e3
        self.tick_us.append(dt)
        if core.command.did_ff:
            self.ff_us.append(dt)
        return tau

    def _count_tracking(self, tracking: bool, ff_updates: int) -> None:
        """Feedforward updates and the wall time spent TRACKING (ff_rate_hz: gaps over 0.5 s - a
        host's stall, not a steady run's 0.1 s counted at its end - are not tracking time)."""
        if tracking:
            self.ff_updates += ff_updates
            w = time.monotonic()
            if self._track_prev is not None and w - self._track_prev < 0.5:
                self.tracking_wall += w - self._track_prev
            self._track_prev = w
        else:
            self._track_prev = None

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
            if self.active:
                self.topics.publish_due(stamp)
        return tau

    def steady_ran(self, n: int, stamp: float, q, v, ff_updates: int) -> None:
        """servo_link in_process: `n` periods ran as steady ones (closed_loop/steady.py: the core's
        tick inside the servo's compiled period; their state topics made from their rows,
        StateTopics.publish_rows), the last on the feedback (stamp, q, v): what :meth:`cycle`
        counts and keeps, once for all of them."""
        self._cycle_stamp = self._published_stamp = self.now = stamp
        self.sim_stamp.sec, self.sim_stamp.nanosec = sec_nsec(stamp)
        self.fb, self.last_fb_wall = (q, v, stamp), time.monotonic()
        self.fb_count += n
        self.commands += n
        self._count_tracking(self.core.state == TRACKING, ff_updates)

    def publish_steady(self, stamps: list, cols: tuple, snap) -> None:
        """servo_link in_process: the state topics due at a steady run's periods (stamps s), from
        what their rows hold - cols: the feedback (q, v), the command tau, the reference sample
        (q_des, v_des, a_des), the model term ff, a row per stamp - and the reference snapshot
        of the run: what :meth:`cycle` publishes after such ticks (StateTopics.publish_rows)."""
        if self.active:
            self.topics.publish_rows(stamps, cols, self.core.robot, self.core.admission, snap)

    def idle_ran(self, n: int, stamp: float, q, v) -> None:
        """servo_link in_process, while this controller is not active (IDLE): `n` of the servo's
        periods ran as idle ones (steady_runs.py; its tick would have done nothing), the last on
        the feedback (stamp, q, v): what :meth:`cycle` keeps of them (the feedback, fresh for an
        activation; the executor's view)."""
        self._cycle_stamp = self._published_stamp = self.now = stamp
        self.sim_stamp.sec, self.sim_stamp.nanosec = sec_nsec(stamp)
        self.fb, self.last_fb_wall = (q, v, stamp), time.monotonic()
        self.fb_count += n
        cmd = self.core.command
        self.latest = Latest(stamp, q, v, self.last_fb_wall, cmd.last_des[0], cmd.last_des[1], cmd.last_acc,
                             cmd.last_tau, cmd.pid.integral_peak)

    def steady_attached(self) -> None:
        """servo_link in_process: steady periods run this controller's ticks from now on: its state
        topics go out together, on the first period of their slot (StateTopics.spread), so the
        periods on the Python path between the steady runs are as few as the topics' rates allow."""
        self.topics.spread = False

    def steady_latest(self, now: float, q, v, q_des, v_des, a_des, tau) -> None:
        """servo_link in_process, during steady periods: the newest tick's view for the executor
        (:class:`Latest`), at the dynamics rate (the steady periods run the core's tick compiled)."""
        self.latest = Latest(now, q, v, time.monotonic(), q_des, v_des, a_des, tau, self.core.command.pid.integral_peak)

    def clock_restarted(self, old: float, new: float) -> None:
        """The servo's sim time went back (a new servo, or its sim rebuilt): a target waiting on
        the old clock is dropped and said so (it would wait, or start at once)."""
        dropped, self.pending = self.pending, None
        self.status.note(f"servo clock restarted ({old:.4f} s -> {new:.4f} s)")
        if dropped is not None:
            self.status.queue(f"the servo's clock restarted ({old:.3f} s -> {new:.3f} s): the waiting target "
                              "stamped on the old clock was dropped (resend it)", StatusEvent.REJECTED)
            if dropped.tag is not None:
                self.events.append(("dropped", dropped.tag, "the servo's clock restarted"))
        self.publish_snapshot()

    def sim_time_msg(self):
        """The sim time of the newest feedback, the clock of every stamp the controller sends
        (read here instead of a /clock subscription: at 100 Hz its callbacks cost the executor
        thread ~13 % of a core on this host, and the loop the GIL meanwhile)."""
        from builtin_interfaces.msg import Time
        return Time(sec=self.sim_stamp.sec, nanosec=self.sim_stamp.nanosec)

    def statistics(self) -> dict:
        """Rates per wall-clock second (PID: commands since the first one; feedforward: updates
        per second of TRACKING), the answer latency (feedback taken -> command published) and
        the core's own tick time.  Any thread (copies of the append-only buffers)."""
        import numpy as np
        out = {}
        if self.first_cmd_wall is not None:
            span = time.monotonic() - self.first_cmd_wall
            out["pid_rate_hz"] = self.commands / span if span > 0 else 0.0
        if self.tracking_wall > 0:
            out["ff_rate_hz"] = self.ff_updates / self.tracking_wall
        for key, buf in (("answer", self.answer_us), ("core_tick", self.tick_us), ("ff_tick", self.ff_us)):
            a = np.array(list(buf))
            if len(a):
                out[f"{key}_p50_us"], out[f"{key}_p99_us"] = float(np.percentile(a, 50)), float(np.percentile(a, 99))
        out["foreign_feedback_ignored"] = self.link.foreign_feedback
        return out
