"""What the controller tells its users: ``~/status`` (one line, latched), ``~/state`` (the same,
structured, latched), ``/diagnostics`` and the log.  Every state change and every rejection is
announced, in order, however briefly it lasted; the executor thread publishes what waits, and
the loop thread publishes a state change at once (its send time is the time of the change)."""
from __future__ import annotations

import collections
import threading
from enum import StrEnum

from ..plumbing import rclpy_tools
from ...shared.states import COMMANDING, FAULT, HOLD


MISMATCH_HOLD = 2.0       # s of HOLD with the integral above model_mismatch_warn before it is said


class StatusEvent(StrEnum):
    """What a ~/state message reports."""
    TRANSITION = "transition"     # the controller entered `state` (or its reason changed)
    REJECTED = "rejected"         # a target was rejected or dropped; the state is unchanged
    SUPERSEDED = "superseded"     # a newer target replaced one before it was validated
    NOTICE = "notice"             # e.g. a model mismatch flagged or cleared


class StatusReporter:
    def __init__(self, node, loop, lifecycle):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from std_msgs.msg import String

        from ..plumbing import qos
        from ..plumbing import names
        self.loop, self.lifecycle = loop, lifecycle
        self.log = node.get_logger()
        self._String, self._DiagArray = String, DiagnosticArray
        # always published (also while inactive: a latched FAULT must stay visible)
        self.status_pub = node.create_publisher(String, "~/status", qos.LATCHED_PUB)
        self.state_pub = node.create_publisher(DiagnosticStatus, "~/state", qos.LATCHED_PUB)
        self.diag_pub = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.diag_name = names.diagnostic_name(node, "controller")
        self.hardware_id = node.get_fully_qualified_name()
        self.counts = {e: 0 for e in StatusEvent}
        self.notes = collections.deque()           # the node's own log lines (the core has its events)
        self._lock = threading.Lock()              # ~/status is published from two threads
        self._queue = collections.deque()          # rejections and notices, each announced
        self._transitions = collections.deque(maxlen=1000)   # (state, reason, event, t, result) per change
        self._last = None                          # (state, reason) last published
        self._open = False                         # quiet until the node's name is known to be unique
        self.mismatch = False
        self._over_since = None                    # monotonic time the integral went above the threshold
        self.superseded = 0
        rclpy_tools.steady_timer(node, loop.shell.diagnostics_period, self.publish_diagnostics)
        rclpy_tools.steady_timer(node, 0.05, self.publish_status)

    # ------------------------------------------------------------ what the other parts say
    def note(self, line: str) -> None:
        """A log line (any thread; logged by the executor thread)."""
        self.notes.append(line)

    def queue(self, reason: str, event: StatusEvent) -> None:
        """A rejection or notice for ~/status, with the state unchanged (any thread)."""
        self._queue.append((self.loop.core.state, reason, event, self.loop.now))

    def transition(self, state, reason: str, t: float, result) -> None:
        """A state change (loop thread): published at once once the name is known unique."""
        self._transitions.append((state, reason, StatusEvent.TRANSITION, t, result))
        if self._open:
            self._flush_transitions()

    # ------------------------------------------------------------ the executor thread
    def publish_status(self):
        core = self.loop.core
        if core.state == FAULT and not self.loop.stopped.is_set():
            self.lifecycle.leave_active()        # a FAULT leaves active (activate resets it)
        ev, notes = core.events, self.notes
        while ev or notes:
            line = ev.pop(0) if ev else notes.popleft()
            # rclpy binds a severity to each call site: one call per severity
            if line.startswith(("FAULT", "trajectory rejected", "goal rejected", "rejected")):
                self.log.error(line)
            else:
                self.log.info(line)
        self._check_mismatch()
        if not self._open:
            if not (self.lifecycle.name_unique or core.state in COMMANDING):
                return
            self._open = True
        with self._lock:
            while self._queue:                    # rejections: every one is announced
                self._emit(*self._queue.popleft())
        self._flush_transitions()                 # and every state change, in order
        with self._lock:
            if (core.state, core.reason) != self._last:
                self._emit(core.state, core.reason, StatusEvent.TRANSITION, self.loop.now, core.result)

    def _check_mismatch(self) -> None:
        """A sustained integral means the model's gravity/inertia is off: most often a payload
        that differs from robot.payload.  Said once per episode (after MISMATCH_HOLD s of HOLD
        above the threshold: a fast trajectory leaves an integral that a right model unwinds in
        HOLD), cleared when it goes away."""
        import time
        core, warn = self.loop.core, self.loop.shell.mismatch_warn
        integ = core.pid.integral_peak if core.state == HOLD else 0.0
        now = time.monotonic()
        if not (warn > 0 and integ > warn):
            self._over_since = None
        elif self._over_since is None:
            self._over_since = now
        sustained = self._over_since is not None and now - self._over_since >= MISMATCH_HOLD
        if sustained and not self.mismatch:
            self.mismatch = True
            self.queue(f"model mismatch: the PID integral carries {integ:.1f} N m (> {warn:g}); is the "
                       f"payload {self.loop.P.payload} kg of robot.payload right?", StatusEvent.NOTICE)
        elif self.mismatch and integ < 0.5 * warn and core.state == HOLD:
            self.mismatch = False
            self.queue(f"model mismatch cleared (integral {integ:.1f} N m)", StatusEvent.NOTICE)

    def _flush_transitions(self) -> None:
        """Publish the queued state changes in order (loop or executor thread)."""
        with self._lock:
            while self._transitions:
                st, why, event, t, result = self._transitions.popleft()
                if (st, why) != self._last:
                    self._emit(st, why, event, t, result)

    def _emit(self, state, reason: str, event: StatusEvent, t: float, result=None) -> None:
        """One status line on ~/status ("STATE: reason") and the same, structured, on ~/state
        (clients read the state from there instead of parsing prefixes; `result`: the last
        trajectory's TrajectoryResult, empty while one runs).  Holds the lock."""
        if event == StatusEvent.TRANSITION:
            self._last = (state, reason)
        self.counts[event] += 1
        self.status_pub.publish(self._String(data=f"{state}: {reason}"))
        level = 2 if state == FAULT else (1 if event == StatusEvent.REJECTED else 0)
        self.state_pub.publish(rclpy_tools.diag_status(
            "delta_control: controller state", self.hardware_id, level, reason,
            {"state": state, "reason": reason, "event": event, "sim_time_s": f"{t:.6f}", "result": result or "",
             **{f"{e}_count": n for e, n in self.counts.items()}}))

    def publish_diagnostics(self):
        loop = self.loop
        c = loop.core
        vals = {"state": c.state, "reason": c.reason, "mode": c.cfg.mode, "loop_mode": loop.shell.loop_mode,
                "servo_link": loop.link.name, "commands_published": loop.commands,
                "feedback_received": loop.fb_count, "commands_resent": loop.resent,
                **{f"gains_{n}": " ".join(f"{k}={v:g}" for k, v in vars(g).items())
                   for n, g in zip(loop.P.joint_names, c.cfg.gains)},
                "trajectories_accepted": c.accepted, "trajectories_rejected": c.rejected,
                "trajectories_aborted": c.constraints.aborted, "goals_reached": c.constraints.goals_reached,
                "goals_missed": c.constraints.goals_missed,
                "last_result": c.result or "",
                "fault_wall_time": loop.fault_wall_time, "targets_superseded": self.superseded,
                "pid_integral_max_Nm": c.pid.integral_peak, "model_mismatch": self.mismatch,
                "drives": loop.drive_report.describe(), "drives_owned": loop.drive_report.owned}
        vals.update(loop.statistics())
        arr = self._DiagArray()
        arr.header.stamp = loop.sim_time_msg()
        arr.status = [rclpy_tools.diag_status(self.diag_name, self.hardware_id, 2 if c.state == FAULT else 0,
                                           f"{c.state}: {c.reason}", vals)]
        self.diag_pub.publish(arr)
