"""The composed loop's steady runs: most of its 5 kHz periods, on their own deadlines, compiled.

After a period of the Python path, :meth:`SteadyRuns.arm` hands the state to the steady periods
of the controller in this process (closed_loop/steady.py) when the controller and the drives
allow it, and counts the periods until the Python side is due again: the observers' topics, the
controller's state topics, a waiting target's start.  :meth:`SteadyRuns.run` then runs the
deadline loop itself in one compiled call without the GIL (steady_kernel.steady_run): each tick
sleeps to its deadline, runs its periods, and the call returns inside the tick where something
is due - that count reached, an operation another thread queued (its OpQueue sets the wake
flag, read every period), a period the Python path must run.  What the run did is then handed
back: its ticks to the deadline loop's statistics, its rows to the samples batches, its counts,
the controller's newest tick to the executor's view (Latest).  :meth:`settle` writes the state
back before anything on the Python path runs.
"""
from __future__ import annotations

import math

import numpy as np

from ...closed_loop import steady_kernel as sk
from ...sim.servo_sim import Feedback


class SteadyRuns:
    def __init__(self, cycle):
        w = cycle.w
        self.cycle, self.w = cycle, w
        self.periods = None                 # SteadyPeriods of the controller in this process
        self.ctrl = None                    # ... that controller
        self.note = ""                      # which path the steady periods run on, and why
        self.steps = self.until = 0         # armed: the sim's period count; the first not to be steady
        self.through = False                # ... which may run in the kernel too (its topics made after it)
        self.busy = None                    # such a period ran: (its period count, the platform at its start)
        self.topic_periods = 0              # periods run so
        self.L = np.zeros(sk.L_SIZE, dtype=np.int64)      # the run's loop state (steady_kernel.L_*)
        self.T = np.zeros((256, 3), dtype=np.int64)       # the ticks it completed: start, deadline, end
        self.rows = np.zeros((cycle.batch.n * 24, cycle.batch.width))   # its samples rows
        self.wake = np.zeros(1, dtype=np.int64)           # set by a put on the servo's or controller's ops
        w.ops.wake = self.wake
        if w.cfg.mode == "realtime":        # compiled before (bringup.make_node), never on the loop
            from ...closed_loop.steady import libc_clock_addresses, status
            self.note = status()
            w.log.info(self.note)
            L = self.L
            L[sk.L_CLOCK], L[sk.L_SLEEP] = libc_clock_addresses()
            L[sk.L_WAKE], L[sk.L_CAP] = self.wake.ctypes.data, len(self.rows)
            L[sk.L_PERIOD], L[sk.L_MAXCATCH] = w._period_ns, w.cfg.in_process_max_catchup

    @property
    def armed(self) -> bool:
        return self.periods is not None and self.periods.armed

    def arm(self) -> None:
        """After the Python path's periods: the next ones steady, if the controller here is
        active and the period it ticked last allows it."""
        w = self.w
        ctrl = w.bus.controller
        if ctrl is None or not ctrl.active or ctrl.fb is None or not self.note:
            return
        if ctrl is not self.ctrl:                     # a controller (re)configured: its own core
            from ...closed_loop.steady import SteadyPeriods
            self.ctrl = ctrl
            self.periods = SteadyPeriods(ctrl.core, w.sim)     # (the kernel: compiled at configure)
            ctrl.steady_attached()
            ctrl.ops.wake = self.wake                 # (its operations end a run too)
        s, sim = self.periods, w.sim
        if s.core is not ctrl.core or abs(ctrl.cfg.update_rate * sim.period - 1.0) > 1e-12:
            return                                    # (a tick per period: the state topics' schedule by steps)
        if not s.arm(ctrl.now):
            return
        steps, cfg = sim.steps, w.cfg
        until = min(steps + (-steps % d) for d in (cfg.feedback_decimation, cfg.platform_decimation,
                                                   cfg.clock_decimation))
        if ctrl.active:
            until = min(until, ctrl.topics.next_busy(steps))
        through = True
        pend = ctrl.pending
        if pend is not None:        # the first period with pend.t0 <= t + dt / 2 (ControllerLoop.service_ops)
            start = max(steps, int(math.floor((pend.t0 - 0.5 * ctrl.cfg.dt) / sim.period)))
            if start <= until:      # (the target starts on the Python path)
                until, through = start, False
        self.steps, self.until, self.through = steps, until, through

    def run(self, start_ns: int):
        """(armed) Steady periods from this tick (started at start_ns) on, on their deadlines,
        until something is due on the Python side.  Returns ((start, deadline) of the tick it
        ended in, or None if none ran; the periods of that tick left to the Python path)."""
        w, c = self.w, self.cycle
        ctrl = w.bus.controller
        self.wake[0] = 0
        if (self.steps >= self.until or ctrl is not self.ctrl
                or not (w.ops.empty() and ctrl.ops.empty())):
            return None, max(1, int(w.periods_due(start_ns, w.cfg.in_process_max_catchup, self.steps)))
        s, L, T, big, b = self.periods, self.L, self.T, self.rows, c.batch
        L[sk.L_START], L[sk.L_DEADLINE], L[sk.L_T0] = start_ns, w.loop.deadline, w._t0_ns
        L[sk.L_UNTIL], L[sk.L_MARGIN] = self.until, int(w.loop.spin_margin_us * 1e3)
        L[sk.L_DUE] = L[sk.L_DROPPED] = L[sk.L_CATCHUP] = 0
        k = c.k
        big[:k] = c._rows[:k]                     # the batch begun
        ran = 0
        while True:
            L[sk.L_ROW] = k
            code = s.run(big, L, T)
            r = int(L[sk.L_ROW])
            if (code == sk.RUN_END and self.through and L[sk.L_DUE] > 0 and r < len(big)
                    and int(s.D[sk.D_STEPS]) == self.until and self.wake[0] == 0):
                if s.period(big, r) == sk.RAN:            # the topics' period itself, in the kernel
                    self.busy = (self.until, s.D[sk.D_PLAT:sk.D_PLAT + 3].tolist())   # (the platform at its start)
                    self.topic_periods += 1
                    r += 1
                    L[sk.L_ROW], L[sk.L_DUE] = r, L[sk.L_DUE] - 1
            ran += r - k
            full = r - r % b.n                    # whole batches: handed over
            if full:
                c.batches_full(big[:full])
            k = r - full
            big[:k] = big[full:r]
            if not (code == sk.RUN_END and r == len(big) and L[sk.L_DUE] > 0):
                break                             # (the rows were full in mid-tick: on with the rest of it)
        c._rows[:k] = big[:k]
        c.k = k
        ticks = int(L[sk.L_TICKS])
        w.loop.stats.record_ticks(T[:ticks])
        w.periods += ticks
        w._t0_ns = int(L[sk.L_T0])
        w.dropped_periods += int(L[sk.L_DROPPED])
        w.catchup_periods += int(L[sk.L_CATCHUP])
        if ran:
            self.steps += ran
            c.count_steady(ran)
            last = big[k - 1] if k else c._rows[b.n - 1]
            ctrl.steady_latest(*s.latest(last[None, :], 0))   # the executor's view of the controller
        if ticks:
            c._drain_foreign()
        return (int(L[sk.L_START]), int(L[sk.L_DEADLINE])), int(L[sk.L_DUE])

    def settle(self) -> None:
        """The steady periods' state back where the Python path keeps it (before it runs); the
        topics of a period the run ran where they were due made now, from that state, as the
        Python path makes them after its period (the controller's, then the observers')."""
        s = self.periods
        if s is None or not s.armed:
            return
        n = s.settle()
        busy, self.busy = self.busy, None
        if n:
            w, c = self.w, self.cycle
            w.last_cmd_step = w.sim.steps - 1
            c._fb = w.sim.feedback()
            row = c._rows[(c.k - 1) % c.batch.n].tolist()      # the last steady period's: its feedback
            q, v = row[1:4], row[4:7]
            self.ctrl.steady_ran(n, row[0], q, v, s.ff_updates, publish=busy is not None)
            if busy is not None:
                c.observe(Feedback(row[0], q, v, row[7:10], w.sim.drives.state), steps=busy[0], platform=busy[1])
