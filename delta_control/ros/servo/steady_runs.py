"""The composed loop's steady runs: most of its 5 kHz periods, on their own deadlines, compiled.

After a period of the Python path, :meth:`SteadyRuns.arm` hands the state to the steady periods
of the controller in this process (closed_loop/steady.py) when the controller and the drives
allow it, and counts the periods the run may last: RUN_PERIODS at most, or up to a waiting
target's start.  :meth:`SteadyRuns.run` then runs the deadline loop itself in one compiled call
without the GIL (steady_kernel.steady_run): each tick sleeps to its deadline, runs its periods,
and the call returns inside the tick where something is due - that count reached, an operation
another thread queued (its OpQueue sets the wake flag, read every period), a period the Python
path must run.  While it runs, the outbox's thread (:meth:`consume`, every ms) makes the topics
of the periods it has run from their rows - the observers' and the controller's: its feedback,
command, reference sample and platform position, what the Python path publishes after such a
period - and their samples batches, and gives the executor's view the controller's newest tick
(Latest).  At the run's end the loop hands over the rest, records the run's ticks in the
deadline loop's statistics and counts its periods; :meth:`settle` writes the state back before
anything on the Python path runs.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from ...closed_loop import steady_kernel as sk
from ...shared.states import IDLE

# the longest steady run (periods; 100 ms at 5 kHz): its topics and samples leave while it runs
# (consume, on the outbox's thread, every ms), its end hands the state back (the tick it ends in:
# 111 us at p50 in a demo's tick profile, a cold cache's): the drive state's repeat, the foreign
# commands, the closure error are the loop's at most this late
RUN_PERIODS = 500


class SteadyRuns:
    def __init__(self, cycle):
        w = cycle.w
        self.cycle, self.w = cycle, w
        self.periods = None                 # SteadyPeriods of the controller in this process
        self.ctrl = None                    # ... that controller
        self.idle_periods = None            # the servo's periods alone, no controller commanding (IDLE_MODE)
        self.cur = None                     # the one armed (or last armed)
        self.run_ctrl = None                # the controller in the process when it was armed (or None)
        self.note = ""                      # which path the steady periods run on, and why
        self.steps = self.until = 0         # armed: the sim's period count; the first not to be steady
        self.snap = None                    # the controller's reference snapshot while armed (its topics)
        self.ended = False                  # the last run reached its count (at a tick's end)
        self.topic_periods = 0              # steady periods whose topics were made from their rows
        self.L = np.zeros(sk.L_SIZE, dtype=np.int64)      # the run's loop state (steady_kernel.L_*)
        self.T = np.zeros((RUN_PERIODS + 16, 3), dtype=np.int64)   # the ticks it completed: start, deadline, end
        b = cycle.batch.n
        self.rows = np.zeros(((RUN_PERIODS + w.cfg.in_process_max_catchup) // b * b + 2 * b, sk.ROW_WIDTH))  # its periods'
        # what consume() hands over while the kernel runs: rows[:made] have their topics,
        # rows[:batched] are in samples batches, row i is period row0 + i; all under `lock`
        self.lock = threading.Lock()
        self.live = False                   # the kernel is writing rows (consume may read them)
        self.made = self.batched = self.row0 = 0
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
            w.bus.outbox.poll = self.consume

    @property
    def armed(self) -> bool:
        return self.cur is not None and self.cur.armed

    @property
    def commanding(self) -> bool:
        """Armed for the controller's periods (not the idle ones)."""
        return self.cur is not None and self.cur is self.periods

    def arm(self) -> None:
        """After the Python path's periods: the next ones steady, if the controller here is
        active and the period it ticked last allows it; idle (the servo's periods alone) if the
        drives are disabled and no controller here commands (none, or one not active, IDLE)."""
        w = self.w
        ctrl = w.bus.controller
        if not self.note:
            return
        if ctrl is None or (not ctrl.active and ctrl.core.state == IDLE and ctrl.pending is None):
            self._arm_idle(ctrl)
            return
        if not ctrl.active or ctrl.fb is None:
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
        self.cur, self.run_ctrl = s, ctrl
        steps = sim.steps
        until = steps + RUN_PERIODS
        pend = ctrl.pending
        if pend is not None:        # the first period with pend.t0 <= t + dt / 2 (ControllerLoop.service_ops)
            until = min(until, max(steps, int(math.floor((pend.t0 - 0.5 * ctrl.cfg.dt) / sim.period))))
        self.steps, self.until = steps, until
        self.snap = ctrl.core.snapshot()

    def _arm_idle(self, ctrl) -> None:
        if self.idle_periods is None:
            from ...closed_loop.steady import SteadyPeriods
            self.idle_periods = SteadyPeriods(None, self.w.sim)
        if not self.idle_periods.arm_idle():
            return
        if ctrl is not None:
            ctrl.ops.wake = self.wake                 # (its operations end a run: an activation)
        self.cur, self.run_ctrl = self.idle_periods, ctrl
        self.steps = self.w.sim.steps
        self.until = self.steps + RUN_PERIODS

    def next_busy(self, steps: int) -> int:
        """The first period >= steps where topics go out: the observers' (decimations of the
        period count) or the controller's (StateTopics.next_busy; while it is active)."""
        cfg = self.w.cfg
        nxt = min(steps + (-steps % d) for d in (cfg.feedback_decimation, cfg.platform_decimation,
                                                 cfg.clock_decimation))
        if self.commanding and self.ctrl.active:
            nxt = min(nxt, self.ctrl.topics.next_busy(steps))
        return nxt

    def run(self, start_ns: int):
        """(armed) Steady periods from this tick (started at start_ns) on, on their deadlines,
        until something is due on the Python side.  Returns ((start, deadline) of the tick it
        ended in, or None if none ran; the periods of that tick left to the Python path: 0 at
        the tick's end, where :attr:`ended` says whether the run is over or goes on)."""
        w, c = self.w, self.cycle
        ctrl = w.bus.controller
        self.wake[0] = 0
        self.ended = False
        if (self.steps >= self.until or ctrl is not self.run_ctrl or not w.ops.empty()
                or (ctrl is not None and not ctrl.ops.empty())):
            return None, max(1, int(w.periods_due(start_ns, w.cfg.in_process_max_catchup, self.steps)))
        s, L, T, big, b = self.cur, self.L, self.T, self.rows, c.batch
        L[sk.L_START], L[sk.L_DEADLINE], L[sk.L_T0] = start_ns, w.loop.deadline, w._t0_ns
        L[sk.L_UNTIL], L[sk.L_MARGIN] = self.until, int(w.loop.spin_margin_us * 1e3)
        L[sk.L_DUE] = L[sk.L_DROPPED] = L[sk.L_CATCHUP] = 0
        k = c.k
        big[:k, :b.width] = c._rows[:k]           # the batch begun
        ran = ticks = 0
        while True:
            with self.lock:
                L[sk.L_ROW] = self.made = k
                self.batched, self.row0 = 0, int(s.D[sk.D_STEPS]) - k
                self.live = True
            code = s.run(big, L, T)
            with self.lock:
                self.live = False
                r, n = int(L[sk.L_ROW]), int(L[sk.L_TICKS])
                t0 = time.perf_counter_ns()
                self._hand_over(r)                # (what consume has not: the last ms or so)
                c.publish_ns += time.perf_counter_ns() - t0      # (what the Python path's _record and observe count)
            if n:                                 # (each call's own: the kernel counts them from 0)
                w.loop.stats.record_ticks(T[:n])
                ticks += n
            ran += r - k
            full = self.batched
            k = r - full
            big[:k] = big[full:r]
            if not (code == sk.RUN_END and r == len(big) and L[sk.L_DUE] > 0):
                break                             # (the rows were full in mid-tick: on with the rest of it)
        c._rows[:k] = big[:k, :b.width]
        c.k = k
        w.periods += ticks
        w._t0_ns = int(L[sk.L_T0])
        w.dropped_periods += int(L[sk.L_DROPPED])
        w.catchup_periods += int(L[sk.L_CATCHUP])
        if ran:
            self.steps += ran
            if s is self.periods:
                c.count_steady(ran)
            else:
                c.count_idle(ran)
        if ticks:
            c._drain_foreign()
        self.ended = int(s.D[sk.D_STEPS]) >= self.until      # (its count reached: hand the state back)
        return (int(L[sk.L_START]), int(L[sk.L_DEADLINE])), int(L[sk.L_DUE])

    def consume(self) -> None:
        """(the outbox's thread, before each flush) While a run goes on: the topics and the whole
        samples batches of the periods it has run since, made from their rows - they leave
        within a ms or two, not at the run's end - and the controller's newest tick for the
        executor's view."""
        with self.lock:
            if self.live:
                self._hand_over(int(self.L[sk.L_ROW]))

    def _hand_over(self, r: int) -> None:
        """(under lock) rows[made:r]'s topics, rows[batched:]'s whole batches, the newest row to
        the executor's view of the controller."""
        if r <= self.made:
            return
        big, c = self.rows, self.cycle
        self._topics(big, self.made, r, self.row0 + self.made)
        self.made = r
        full = r - r % c.batch.n
        if full > self.batched:
            c.batches_full(big[self.batched:full, :c.batch.width])
            self.batched = full
        if self.cur is self.periods:
            self.run_ctrl.steady_latest(*self.cur.latest(big[r - 1]))

    def _topics(self, rows, k: int, r: int, first: int) -> None:
        """The topics due in the periods of rows[k:r] (the first one is period `first`), made
        from their rows: the observers' and, while it is active, the controller's.  What is due
        is decided here, the messages are made on the outbox's thread from copies of the rows."""
        end, p = first + r - k, self.next_busy(first)
        if p >= end:
            return
        steps = []
        while p < end:
            steps.append(p)
            p = self.next_busy(p + 1)
        x = rows[[k + p - first for p in steps]]          # (a copy: the next run writes over the rows)
        self.cycle.observe_rows(steps, x[:, 0:10], x[:, sk.ROW_PLAT:sk.ROW_PLAT + 3])
        if self.commanding and self.ctrl.active:
            s = self.cur
            a = s.reference_acc(x[:, sk.ROW_K].astype(np.intp))
            self.ctrl.publish_steady(x[:, 0].tolist(), (x[:, 1:4], x[:, 4:7], x[:, 10:13], x[:, 13:16],
                                                        x[:, sk.ROW_VREF:sk.ROW_VREF + 3], a, x[:, 16:19]), self.snap)
        self.topic_periods += len(steps)

    def settle(self) -> None:
        """The steady periods' state back where the Python path keeps it (before it runs)."""
        s = self.cur
        if s is None or not s.armed:
            return
        n = s.settle()
        if n:
            w, c = self.w, self.cycle
            c._fb = w.sim.feedback()
            row = c._rows[(c.k - 1) % c.batch.n].tolist()      # the last steady period's: its feedback
            if s is self.periods:
                w.last_cmd_step = w.sim.steps - 1
                self.ctrl.steady_ran(n, row[0], row[1:4], row[4:7], s.ff_updates)
            elif self.run_ctrl is not None:
                self.run_ctrl.idle_ran(n, row[0], row[1:4], row[4:7])
