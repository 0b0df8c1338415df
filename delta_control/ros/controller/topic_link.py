"""servo_link topics: the controller reaches a servo in another process (or host) over DDS.

A thread of its own blocks on ``/delta/servo/joint_feedback`` (raw bytes, with the sender's GID),
runs one tick per new feedback and publishes one command on ``/delta/servo/effort_command``
(bytes).  Trust: at activate the controller binds feedback and drive state to the servo that
answered its enable (their publishers' GIDs); another source after that is a conflict, never a
switch of source.
"""
from __future__ import annotations

import math
import threading
import time

from ...shared.states import COMMANDING, FAULT, DriveReport, DriveState
from ..plumbing.wire import encode_float64_array
from ..plumbing.ffi import BlockingTake
from ..plumbing.newest import NewestBySequence

from ..plumbing.names import COMMAND as CMD_TOPIC, DRIVE_STATE as DRIVE_STATE_TOPIC, FEEDBACK as FEEDBACK_TOPIC

LIVE_EVERY = 5       # ticks between two looks at the best-effort drive-state reader (1 ms at 5 kHz)


class TopicLink:
    name = "topics"

    def __init__(self, node, rt_node, loop):
        from diagnostic_msgs.msg import DiagnosticStatus
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from ..plumbing import qos
        from ..plumbing.wire import JointStateLayout
        from ..plumbing import ffi
        from ..plumbing.ffi import SenderTake, publisher_gid
        # without the rcl/rmw fast paths no message carries its sender: nothing is checked by GID
        # (ffi.fallback_notice says so once)
        self.gids = ffi.available()
        self.loop, self.rt_node = loop, rt_node
        lock = loop.shell.loop_mode == "lockstep"
        # the hot path: feedback taken raw (with its sender) by a thread that blocks on it
        self.fb_raw_sub = rt_node.create_subscription(JointState, FEEDBACK_TOPIC, lambda _m: None,
                                                      qos.HOT_SUB_LOCKSTEP if lock else qos.HOT_SUB_REALTIME, raw=True)
        self.fb_layout = JointStateLayout(loop.P.joint_names)
        # the command publisher belongs to the node named /controller: the servo takes commands
        # from this publisher only (by its GID), found through that name in the ROS graph
        self.cmd_pub = node.create_publisher(Float64MultiArray, CMD_TOPIC, qos.HOT_PUB)
        self.cmd_gid = publisher_gid(self.cmd_pub, node)
        # the drives' latched state, taken raw with its sender's GID by the loop thread
        # (wire.SenderTake; rclpy's MessageInfo has no GID), by two readers: the latched one (the
        # newest for a late joiner, every sample in order) and a best-effort one (each sample as
        # it arrives: after a stall of this process the latched reader can hold the newer ones
        # for seconds behind a lost one); the newest by the servo's sequence wins
        self.drive_state_subs = tuple(SenderTake(rt_node.create_subscription(
            DiagnosticStatus, DRIVE_STATE_TOPIC, lambda _m: None, profile, raw=True))
            for profile in (qos.LATCHED, qos.LIVE))
        self._ds_newest = NewestBySequence()
        self._refreshes = 0
        self._DiagnosticStatus = DiagnosticStatus
        self.bound: tuple[bytes, bytes] | None = None     # (feedback GID, drive-state GID)
        self.fb_sender = b""               # sender of the newest feedback (before binding)
        self.ds_sender = b""               # sender of the newest drive state
        self.fb_seen: dict[bytes, float] = {}   # feedback sender -> monotonic time of its newest message
        self.drive_values: dict = {}       # the newest drive state's key-values
        self._conflict = ""
        self.foreign_feedback = 0
        self._last_cmd = None
        self._peeked = None                # a feedback taken by the last look before a stale FAULT
        self._thread = None

    # ------------------------------------------------------------ what the loop asks of a link
    def refresh(self, urgent: bool = False) -> None:
        """The drives' state, taken raw with its sender (loop thread, between ticks): the latched
        reader every tick, the best-effort one (for after a stall) every LIVE_EVERY ticks or when
        `urgent` (an operation waits): an empty take costs ~2.5 us, and a period has 200."""
        latched, live = self.drive_state_subs
        self._drain_drive_state(latched)
        self._refreshes += 1
        if urgent or self._refreshes % LIVE_EVERY == 0:
            self._drain_drive_state(live)

    def _drain_drive_state(self, sub) -> None:
        from rclpy.serialization import deserialize_message
        while True:
            m = sub.take()
            if m is None:
                return
            data, gid = m
            if self.bound is not None and gid != self.bound[1]:
                self.conflict(f"a drive state from a publisher that is not the activated servo (gid {gid.hex()})")
                continue
            try:
                msg = deserialize_message(data, self._DiagnosticStatus)
            except Exception as e:
                self.loop.status.note(f"ignored undecodable drive state ({type(e).__name__})")
                continue
            if gid != self.ds_sender:
                self.loop.status.note(f"drive state from publisher {gid.hex()}")
            self.ds_sender = gid
            self._on_drive_state(msg, gid)

    def _on_drive_state(self, msg, gid: bytes = b"") -> None:
        vals = {kv.key: kv.value for kv in msg.values}
        # (a restarted servo counts from 0 again: its publishers' GIDs are new, and it names its
        # feedback publisher, which tells it apart where the GIDs are missing)
        if not self._ds_newest.take((gid, vals.get("feedback_gid", "")), vals.get("sequence", "")):
            return                                # the other reader's copy, or older than one taken
        try:
            state = DriveState(vals.get("state", "unknown"))
        except ValueError:
            state = DriveState.UNKNOWN
        owned = vals.get("owner_gid", "") == self.cmd_gid.hex() if self.gids else bool(vals.get("owner_node"))
        try:
            made = float(vals.get("sim_time_s", ""))
        except ValueError:
            made = -math.inf                      # a report of unknown age confirms no enable
        report = DriveReport(state, vals.get("fault_reason", ""), owned, vals.get("brake_engaged", "True") == "True",
                             made)
        self.drive_values = vals
        if self.bound is not None and self.gids and vals.get("feedback_gid") != self.bound[0].hex():
            self.conflict(f"the drive state names another feedback publisher ({vals.get('feedback_gid')})")
            return
        if report != self.loop.drive_report:
            self.loop.status.note(report.describe()
                                  + (f"; owner {vals.get('owner_node') or '-'}" if state == DriveState.ENABLED else ""))
        self.loop.drive_report = report           # (the newest, also when it says the same: its age)

    def owner(self) -> str:
        v = self.drive_values
        return f"owner {v.get('owner_node') or '?'}, gid {v.get('owner_gid') or '?'}"

    def conflict(self, why: str) -> None:
        """Another publisher on the bound feedback or drive state: a FAULT after a controlled
        stop on the bound servo's feedback (said once per binding)."""
        self.foreign_feedback += 1
        if self._conflict:
            return
        self._conflict = why
        self.loop.status.note(f"source conflict: {why}")
        self.loop.request_stop(f"source conflict: {why}", FAULT)

    def bind(self) -> str:
        """(loop thread, after the drives confirmed) bind to the servo whose feedback and drive
        state arrived: '' or why not."""
        d = self.drive_values.get("feedback_gid", "")
        if self.gids and d != self.fb_sender.hex():
            return (f"the drive state names feedback publisher {d or '-'} but feedback comes from "
                    f"{self.fb_sender.hex() or '-'}")
        self.bound, self._conflict = (self.fb_sender, self.ds_sender), ""
        return ""

    def unbind(self) -> None:
        self.bound = None

    def one_servo(self) -> str:
        """(loop thread) '' if joint feedback comes from exactly one publisher now (within 0.5 s)
        and the drive state from the same process, else why not: a stray publisher on either
        topic, and the controller does not choose between them.  (A crashed servo's endpoints can
        linger in the graph for its DDS lease: what counts is who publishes.)"""
        from ..plumbing.ffi import same_participant
        if not self.gids:
            return ""                         # (no senders to compare: ffi's fallback)
        now = time.monotonic()
        live = [g for g, t in list(self.fb_seen.items()) if now - t < 0.5]
        if len(live) != 1:
            return (f"joint feedback from {len(live)} publishers ({', '.join(g.hex() for g in live)}); the controller "
                    "binds to one servo only: not enabling")
        if not same_participant(self.ds_sender, live[0]):
            return (f"the drive state ({self.ds_sender.hex() or 'none'}) and the joint feedback ({live[0].hex()}) "
                    "come from different processes: not enabling")
        return ""

    # ------------------------------------------------------------ the thread
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="feedback-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self.loop.stopped.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _decode(self, data: bytes, gid: bytes):
        """(q, v, stamp_s) from feedback bytes: the struct path for our layout, rclpy for another
        (joint names in another order); None, with the reason noted, for anything else."""
        self.fb_sender = gid
        names_ok = self.loop.P.joint_names
        d = self.fb_layout.decode(data)
        if d is None:
            from rclpy.serialization import deserialize_message
            from sensor_msgs.msg import JointState
            try:
                m = deserialize_message(data, JointState)
            except Exception as e:
                self.loop.status.note(f"ignored undecodable joint feedback ({type(e).__name__})")
                return None
            names = list(m.name)
            if sorted(names) != sorted(names_ok) or len(m.position) != 3 or len(m.velocity) != 3:
                self.loop.status.note(f"ignored joint feedback with names {names}, {len(m.position)} positions / "
                                      f"{len(m.velocity)} velocities")
                return None
            order = [names.index(n) for n in names_ok]
            d = (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, [m.position[i] for i in order],
                 [m.velocity[i] for i in order], None)
        stamp, q, v, _ = d
        if not all(math.isfinite(x) for x in q + v):
            self.loop.status.note("ignored joint feedback with NaN/inf")
            return None
        return q, v, stamp

    def _take_newest(self, take):
        """Drain the feedback queue: the newest valid feedback wins; every sender is checked."""
        m, self._peeked = self._peeked, None
        newest, seen, bound, t_seen = None, self.fb_seen, self.bound, time.monotonic()
        while True:
            if m is None:
                m = take.take()
                if m is None:
                    break
            gid = m[1]
            if bound is not None and gid != bound[0]:
                self.conflict(f"joint feedback from a publisher that is not the activated servo (gid {gid.hex()})")
                m = None
                continue
            seen[gid] = t_seen
            newest, m = m, None
        return None if newest is None else self._decode(*newest)

    def _publish(self, data) -> None:
        self.cmd_pub.publish(data)
        self.loop.commands += 1             # every publish counts (the bag sees them all)

    def _run(self):
        """The servo's feedback drives the controller (the plant owns time, as a drive bus's sync
        cycle does): block in an rcl wait set (GIL released), take the newest feedback raw, run
        one tick at its stamp, publish one command (bytes), then the state topics.
          realtime  the servo publishes every period; no feedback for feedback_timeout (wall)
                    while commanding -> FAULT
          lockstep  the servo steps once per command; a command not answered within
                    lockstep_feedback_timeout (wall) -> FAULT; a republished state already
                    answered is answered again."""
        from dataclasses import replace

        from ...control.rt_loop import apply_thread_options
        loop = self.loop
        lock = loop.shell.loop_mode == "lockstep"
        from ..plumbing.ffi import set_timer_slack_ns
        for note in apply_thread_options(loop.opts if not lock else replace(loop.opts, sched_fifo=0), set_timer_slack_ns):
            loop.status.note(f"controller loop: {note}")
        limit = loop.shell.lockstep_feedback_timeout if lock else loop.cfg.feedback_timeout
        take = BlockingTake(self.rt_node, self.fb_raw_sub)
        last_stamp = commanded_stamp = -1.0
        sent_at = None                         # wall (monotonic) of the unanswered command (lockstep)
        while not loop.stopped.is_set():
            take.wait(min(0.05, limit))
            t_take = time.perf_counter_ns()
            f = self._take_newest(take)
            now_w = time.monotonic()
            if f is None:
                loop.service_ops()             # enable/disable must work without feedback too
                if loop.core.state in COMMANDING:
                    since = sent_at if lock else (loop.last_fb_wall if loop.fb is not None else None)
                    # (one short last look first: after a host-wide stall the servo needs a moment)
                    if since is not None and now_w - since > limit and not (take.wait(0.02) and self._peek(take)):
                        what = "no answer to the last command" if lock else "no joint feedback"
                        loop.fault(f"stale feedback: {what} for {1e3 * (now_w - since):.0f} ms (limit "
                                   f"{1e3 * limit:.0f} ms); commands stopped")
                        sent_at = None
                    # lockstep: a state that arrived before enable was never answered: answer it now
                    if lock and loop.fb is not None and commanded_stamp < last_stamp:
                        f = loop.fb
                if f is None:
                    continue
            q, v, stamp = f
            if stamp < last_stamp - 0.5 * loop.cfg.dt:
                loop.clock_restarted(last_stamp, stamp)
                last_stamp = commanded_stamp = -1.0
            loop.fb, last_stamp, loop.last_fb_wall = f, max(last_stamp, stamp), now_w
            loop.fb_count += 1
            if stamp <= commanded_stamp:
                # lockstep: the servo republishes a state while it waits for a command: our answer
                # to it was lost (e.g. sent before its reader matched): answer it again
                if lock and stamp == commanded_stamp and self._last_cmd is not None and loop.core.state in COMMANDING:
                    self._publish(self._last_cmd)
                    loop.resent += 1
                    sent_at = now_w
                continue
            sent_at = None
            tau = loop.tick_at(stamp, q, v)
            if tau is not None:
                self._last_cmd = encode_float64_array(tau)       # bytes from rclpy's own template
                self._publish(self._last_cmd)
                commanded_stamp, sent_at = stamp, now_w
                loop.answer_us.append((time.perf_counter_ns() - t_take) / 1e3)
                if loop.first_cmd_wall is None:
                    loop.first_cmd_wall = now_w
            if loop.active:
                loop.topics.publish_due(stamp)

    def _peek(self, take) -> bool:
        """Is there a feedback to take now?  (It is taken and kept for the next drain.)"""
        m = take.take()
        self._peeked = m
        return m is not None
