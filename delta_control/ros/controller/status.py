"""What the controller tells its users: ``~/status`` (one line, latched), ``~/state`` (the same,
structured, latched), ``/diagnostics`` and the log.

:class:`StatusOut` is the loop's: every state change and every rejection is announced, in order,
however briefly it lasted, by the loop thread alone (no lock), through the outbox (the messages
are built on the outbox's thread).  :class:`StatusReporter` is the executor's: it logs what the
loop and the core said, deactivates the node on a FAULT, flags a model mismatch, and asks the
loop for /diagnostics once a period."""
from __future__ import annotations

import collections
import time
from enum import StrEnum

from ...shared.states import COMMANDING, FAULT, HOLD
from ..plumbing import rclpy_tools

MISMATCH_HOLD = 2.0       # s of HOLD with the integral above model_mismatch_warn before it is said


class StatusEvent(StrEnum):
    """What a ~/state message reports."""
    TRANSITION = "transition"     # the controller entered `state` (or its reason changed)
    REJECTED = "rejected"         # a target was rejected or dropped; the state is unchanged
    SUPERSEDED = "superseded"     # a newer target replaced one before it was validated
    NOTICE = "notice"             # e.g. a model mismatch flagged or cleared


class StatusOut:
    """~/status and ~/state, published by the loop thread (its methods are the loop's; other
    threads post them).  Quiet until :meth:`open` (the node's name is known to be unique); what
    happened meanwhile goes out then, in order."""

    def __init__(self, node, out):
        from diagnostic_msgs.msg import DiagnosticStatus
        from std_msgs.msg import String

        from ..plumbing import qos
        self._String, self.out = String, out
        self.hardware_id = node.get_fully_qualified_name()
        # always published (also while inactive: a latched FAULT must stay visible)
        self.status_pub = node.create_publisher(String, "~/status", qos.LATCHED_PUB)
        self.state_pub = node.create_publisher(DiagnosticStatus, "~/state", qos.LATCHED_PUB)
        self.counts = {e: 0 for e in StatusEvent}
        self.notes: collections.deque = collections.deque()    # log lines for the executor (any thread appends)
        self.state_now = ("IDLE", 0.0)                          # (state, sim time) the loop reports (set_state)
        self._held: list = []                                   # what waits for open()
        self._last = None                                       # (state, reason) last published
        self.is_open = False

    def note(self, line: str) -> None:
        """A log line (any thread; the executor logs it)."""
        self.notes.append(line)

    def set_state(self, state, now: float) -> None:
        self.state_now = (state, now)

    def queue(self, reason: str, event: StatusEvent) -> None:
        """A rejection or notice, the state unchanged (loop thread)."""
        st, now = self.state_now
        self._say(st, reason, event, now, None)

    def transition(self, state, reason: str, t: float, result) -> None:
        """A state change (loop thread)."""
        self.state_now = (state, t)
        if (state, reason) != self._last:
            self._say(state, reason, StatusEvent.TRANSITION, t, result)

    def open(self) -> None:
        """(loop thread) Publish from now on, what waited first."""
        self.is_open = True
        held, self._held = self._held, []
        for item in held:
            self._emit(*item)

    def _say(self, state, reason, event, t, result) -> None:
        if event == StatusEvent.TRANSITION:
            self._last = (state, reason)
        if self.is_open:
            self._emit(state, reason, event, t, result)
        else:
            self._held.append((state, reason, event, t, result))

    def _emit(self, state, reason: str, event: StatusEvent, t: float, result=None) -> None:
        """One line on ~/status ("STATE: reason") and the same, structured, on ~/state (clients
        read the state from there instead of parsing prefixes; `result`: the last trajectory's
        TrajectoryResult, empty while one runs)."""
        self.counts[event] += 1
        counts = {f"{e}_count": n for e, n in self.counts.items()}
        self.out(self.status_pub, self._String(data=f"{state}: {reason}"))
        level = 2 if state == FAULT else (1 if event == StatusEvent.REJECTED else 0)
        hw = self.hardware_id
        self.out(self.state_pub, lambda: rclpy_tools.diag_status(
            "delta_control: controller state", hw, level, reason,
            {"state": state, "reason": reason, "event": event, "sim_time_s": f"{t:.6f}", "result": result or "",
             **counts}))


class StatusReporter:
    """The executor's side: the log, leaving active on a FAULT, the model-mismatch notice, the
    /diagnostics request.  It reads the loop's snapshot and latest sample only."""

    def __init__(self, node, loop, lifecycle):
        from diagnostic_msgs.msg import DiagnosticArray

        from ..plumbing import names
        self.loop, self.lifecycle = loop, lifecycle
        self.log = node.get_logger()
        self.diag_pub = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self.diag_name = names.diagnostic_name(node, "controller")
        self.hardware_id = node.get_fully_qualified_name()
        self.mismatch = False
        self._over_since = None                    # monotonic time the integral went above the threshold
        self._opened = False
        self.superseded = 0                        # targets replaced before validation (the intake counts)
        self.rejected = 0                          # targets the intake and the action refused
        rclpy_tools.steady_timer(node, loop.shell.diagnostics_period, self.request_diagnostics)
        rclpy_tools.steady_timer(node, 0.05, self.publish_status)

    def publish_status(self) -> None:
        loop = self.loop
        snap = loop.snap
        if snap.state == FAULT and not loop.stopped.is_set():
            self.lifecycle.leave_active()        # a FAULT leaves active (activate resets it)
        for q in (loop.log_lines, loop.status.notes):
            while q:
                line = q.popleft()
                # rclpy binds a severity to each call site: one call per severity
                if line.startswith(("FAULT", "trajectory rejected", "goal rejected", "rejected")):
                    self.log.error(line)
                else:
                    self.log.info(line)
        self._check_mismatch(snap)
        if not self._opened and (self.lifecycle.name_unique or snap.state in COMMANDING):
            self._opened = True
            loop.post(loop.status.open)

    def _check_mismatch(self, snap) -> None:
        """A sustained integral means the model's gravity/inertia is off: most often a payload
        that differs from robot.payload.  Said once per episode (after MISMATCH_HOLD s of HOLD
        above the threshold: a fast trajectory leaves an integral that a right model unwinds in
        HOLD), cleared when it goes away."""
        loop, warn = self.loop, self.loop.shell.mismatch_warn
        latest = loop.latest
        integ = latest.integral_peak if latest is not None and snap.state == HOLD else 0.0
        now = time.monotonic()
        if not (warn > 0 and integ > warn):
            self._over_since = None
        elif self._over_since is None:
            self._over_since = now
        sustained = self._over_since is not None and now - self._over_since >= MISMATCH_HOLD
        say = None
        if sustained and not self.mismatch:
            self.mismatch = True
            say = (f"model mismatch: the PID integral carries {integ:.1f} N m (> {warn:g}); is the payload "
                   f"{snap.robot.params.payload} kg of robot.payload right?")
        elif self.mismatch and integ < 0.5 * warn and snap.state == HOLD:
            self.mismatch = False
            say = f"model mismatch cleared (integral {integ:.1f} N m)"
        if say:
            loop.post(lambda: loop.status.queue(say, StatusEvent.NOTICE))

    def request_diagnostics(self) -> None:
        """Once a diagnostics period: the loop gathers its counters (cheap), the outbox builds
        and publishes the DiagnosticArray (the percentiles are computed there)."""
        loop = self.loop
        extra = {"targets_superseded": self.superseded, "targets_rejected_at_validation": self.rejected,
                 "model_mismatch": self.mismatch}
        loop.post(lambda: loop.status.out(self.diag_pub, self._diagnostics(self._counters(loop, extra))))

    def _counters(self, loop, extra: dict) -> dict:
        """(loop thread) The values of this instant."""
        c = loop.core
        return {"state": c.state, "reason": c.reason, "mode": c.cfg.mode, "loop_mode": loop.shell.loop_mode,
                "servo_link": loop.link.name, "commands_published": loop.commands,
                "feedback_received": loop.fb_count, "commands_resent": loop.resent,
                **{f"gains_{n}": " ".join(f"{k}={v:g}" for k, v in vars(g).items())
                   for n, g in zip(loop.P.joint_names, c.cfg.gains)},
                "trajectories_accepted": c.accepted, "trajectories_rejected": c.rejected + extra.pop(
                    "targets_rejected_at_validation"),
                "trajectories_aborted": c.constraints.aborted, "goals_reached": c.constraints.goals_reached,
                "goals_missed": c.constraints.goals_missed, "last_result": c.result or "",
                "fault_wall_time": loop.fault_wall_time, "pid_integral_max_Nm": c.command.pid.integral_peak,
                "drives": loop.drive_report.describe(), "drives_owned": loop.drive_report.owned,
                "stamp": (loop.sim_stamp.sec, loop.sim_stamp.nanosec), **extra}

    def _diagnostics(self, vals: dict):
        """A builder the outbox calls (its thread): the DiagnosticArray of these values."""
        loop, name, hw, Arr = self.loop, self.diag_name, self.hardware_id, None

        def build():
            from diagnostic_msgs.msg import DiagnosticArray
            v = dict(vals)
            sec, nsec = v.pop("stamp")
            v.update(loop.statistics())
            arr = DiagnosticArray()
            arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nsec
            arr.status = [rclpy_tools.diag_status(name, hw, 2 if v["state"] == FAULT else 0,
                                                  f"{v['state']}: {v['reason']}", v)]
            return arr
        return build
