"""The servo's loop when its controller is in another process (or host): feedback out as bytes
on ``/delta/servo/joint_feedback`` every period, the owner's commands in from
``/delta/servo/effort_command`` (taken raw with their sender and source timestamp).

  realtime  one sync cycle per period of a 5 kHz deadline loop (:meth:`tick`)
  lockstep  one period per command, answered by the new feedback (:meth:`run`)
"""
from __future__ import annotations

import collections
import time

from ..plumbing.msgs import sec_nsec
from ...shared.states import DriveState
from .ownership import CMD_TOPIC


class ServoTopicLoop:
    def __init__(self, w):
        """w: the servo worker (sim, cfg, ownership, publishers, counters)."""
        from std_msgs.msg import Float64MultiArray

        from ..plumbing import qos
        from ..plumbing.ffi import BlockingTake, SenderTake
        self.w = w
        lock = w.cfg.mode == "lockstep"
        self.cmd_sub = SenderTake(w.rt_node.create_subscription(
            Float64MultiArray, CMD_TOPIC, lambda _m: None, qos.HOT_SUB_LOCKSTEP if lock else qos.HOT_SUB_REALTIME,
            raw=True))
        self._cmd_wait = BlockingTake(w.rt_node, self.cmd_sub.subscription)   # its wait (the latch)
        # freshness: which feedback does each command answer (by its DDS source timestamp)?
        # (index, wall ns) of each feedback published; the index is the sync cycle (realtime: the
        # report comes first in its cycle) or the step that produced it (lockstep: after the step)
        self._rt = not lock
        self._fb_sent = collections.deque(maxlen=256)
        self.fresh_periods = 0                # periods whose new command answers the previous feedback
        self.cmd_lag = collections.deque(maxlen=20000)    # periods from the answered feedback to its use
        self._fresh_cmd = False
        self._latch_ns = int(w.cfg.command_latch_us * 1e3)
        self.stale_commands = 0               # lockstep: commands that answered an older state (dropped)
        self.published_commanded = 0          # feedback published after the first owner command was sent
        self._first_cmd_sent = False

    # ------------------------------------------------------------ commands in
    def _take_command(self):
        """The next command from the owner (bytes) or None; other senders' are counted and dropped
        while the drives are owned.  Unowned (disabled) drives apply nothing, whoever sends."""
        while True:
            m = self.cmd_sub.take()
            if m is None:
                return None
            data, gid = m
            if self.w.own.arrived(gid):
                sent = self.cmd_sub.source_timestamp_ns
                if not self._first_cmd_sent:
                    # count from the command's send time, as a recording of both topics does
                    self._first_cmd_sent = True
                    self.published_commanded = sum(1 for _s, wall, _k in self._fb_sent if wall >= sent)
                self._note_lag(sent)
                return data

    def _note_lag(self, sent_ns: int) -> None:
        """Lag in periods between the feedback a command answers (the newest one published before
        the command was sent) and the period that applies it; 1 = answers the previous period."""
        w = self.w
        now = w.periods if self._rt else w.sim.steps + 1
        for step, wall, _sim_step in reversed(self._fb_sent):      # newest first: usually 1-3 looks
            if wall <= sent_ns:
                lag = now - step
                self.cmd_lag.append(lag)
                self._fresh_cmd = lag <= 1
                return

    def _take_latest_command(self):
        last = None
        while True:
            m = self._take_command()
            if m is None:
                return last
            last = m

    def _apply(self, data) -> None:
        from ..plumbing.wire import decode_float64_array
        w = self.w
        try:
            values = decode_float64_array(data)
        except Exception as e:                 # undecodable bytes: rejected like any bad command
            values = f"undecodable message ({type(e).__name__})"
        w.waited_since_cmd = 0
        if w.sim.drives.stopping:              # the drives stop on their own: nothing to apply
            return
        ok = w.sim.command(values)
        w.commands += 1
        w.last_cmd_step = w.sim.steps
        if not ok:
            w.note_rejected()

    # ------------------------------------------------------------ feedback out
    def _publish(self, fb):
        """Feedback as bytes, stamped with sim time (the clock of the whole system)."""
        w = self.w
        sec, nsec = sec_nsec(fb.t)
        data = w.fb_layout.encode(sec, nsec, fb.position, fb.velocity, fb.effort)
        # the time BEFORE the publish: an answer can be sent before publish() has returned
        self._fb_sent.append((w.periods if self._rt else w.sim.steps, time.time_ns(), w.sim.steps))
        w.fb_pub.publish(data)
        w.published += 1
        if self._first_cmd_sent:
            self.published_commanded += 1
        steps = w.sim.steps
        if w.clock_pub is not None and steps % w.cfg.clock_decimation == 0:
            c = w.clock_msg
            c.clock.sec, c.clock.nanosec = sec, nsec
            w.clock_pub.publish(c)
        if steps % w.cfg.platform_decimation == 0:
            x, y, z = w.sim.platform_position()
            w.plat_pub.publish(w.plat_layout.encode(sec, nsec, float(x), float(y), float(z)))

    # ------------------------------------------------------------ the loops
    def tick(self, start_ns):
        """One sync cycle, in the order of a drive bus: at the deadline the drives report the
        state sampled now (the result of the last period's step), then latch the newest command
        (the answer to the previous cycle's report, waited for up to command_latch_us) and run
        the period with it.  So the controller has a whole period to answer, and its command acts
        one period after the state it answers was sampled (lockstep has no such delay).
        Physics follows the wall clock like a real robot: after a host stall the sim runs the
        missed periods (up to max_catchup, holding the newest command as drives do); a longer
        stall is dropped from sim time and counted."""
        w = self.w
        w.drain_ops()
        self._publish(w.sim.feedback())
        self._fresh_cmd = False
        msg = self._take_latest_command()
        latch = self._latch_ns
        if latch and not self._fresh_cmd and w.own.owner is not None:
            # the command latch: wait (blocking, GIL released, bounded) for the answer to the last
            # feedback, as a drive bus latches its outputs at a shifted point of the cycle
            t_end = start_ns + latch
            while True:
                left = t_end - time.perf_counter_ns()
                if left <= 0 or not self._cmd_wait.wait(left * 1e-9):
                    break
                m = self._take_latest_command()
                if m is not None:
                    msg = m
                    if self._fresh_cmd:
                        break
        if msg is not None:
            self._apply(msg)
        w.periods += 1
        self.fresh_periods += self._fresh_cmd
        due = w.periods_due(start_ns, w.cfg.max_catchup)
        pace = w.cfg.pace_to_commands
        if pace and w.sim.drives.state == DriveState.ENABLED and w.sim.steps - w.last_cmd_step >= pace:
            # the controller is behind (host stall): sim time waits for it instead of the robot
            # running on the held command; counted, and the same state is repeated
            w.hold_time_one_period()
            # a wall-time watchdog while paced: pacing never disables the drives' watchdog
            w.waited_since_cmd += 1
            timeout, waited = w.cfg.pace_timeout, w.waited_since_cmd * w.cfg.period
            if waited > timeout + 1e-12:
                w.sim.trip(f"command timeout: no valid command for {1e3 * waited:.1f} ms of wall time "
                           f"(pace_timeout {1e3 * timeout:.1f} ms, counted while paced)")
                w.fault_wall_time = time.time()
            w.reporter.publish_drive_state()
            return
        was = w.sim.drives.state
        fb = w.sim.step(max(1, int(due)))
        if fb.state == DriveState.FAULT and was != DriveState.FAULT:
            w.fault_wall_time = time.time()
        w.reporter.publish_drive_state()

    def run(self):
        """Lockstep: advance one period per command; republish the state while no command comes."""
        w = self.w
        sim, report = w.sim, w.reporter.publish_drive_state
        self._publish(sim.feedback())
        report()
        last_pub = time.monotonic()
        while not w.stopped.is_set():
            w.drain_ops()
            report()
            msg = self._take_command()
            if msg is not None and self._fb_sent and self.cmd_sub.source_timestamp_ns < self._fb_sent[-1][1]:
                self.stale_commands += 1        # sent before the newest state: it answers an older one
                continue
            if msg is None and sim.drives.stopping:
                # a quick stop is the drives' own motion: it runs without commands
                self._publish(sim.step())
                report()
                last_pub = time.monotonic()
                continue
            if msg is None:
                now = time.monotonic()
                if now - last_pub > w.cfg.republish_period:
                    self._publish(sim.feedback())
                    last_pub = now
                time.sleep(20e-6)
                continue
            self._apply(msg)
            self._publish(sim.step())
            report()
            last_pub = time.monotonic()
