"""A periodic loop on absolute deadlines for a dedicated thread (no ROS).

Each cycle sleeps until ``deadline - spin_margin``, then spins on ``perf_counter_ns`` to the
deadline, runs the work, and schedules the next deadline one period later.  A cycle that ends
after its successor's deadline skips the missed deadlines (counted) - the loop never catches up
in bursts.  Measured on this machine (shared/research/measurements.md): this "hybrid" loop holds
the same rate as an empty loop, where a plain rclpy timer reaches ~3.5-3.8 kHz of 5 kHz.

:class:`LoopStats` keeps ring buffers of period, lateness and work time for percentiles.
"""
from __future__ import annotations

import gc
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

_now = time.perf_counter_ns


def ring_ticks(ticks, n, prev, i, period_ns, per, late, work):
    """Ticks (start, deadline, end ns) into the rings per/late/work (us) from slot i, each
    tick's period from the previous start `prev`: (the next slot, the deadlines the overruns
    skipped).  One copy: compile_ring compiles this source."""
    size = len(per)
    missed = 0
    for k in range(n):
        start, deadline, end = ticks[k, 0], ticks[k, 1], ticks[k, 2]
        per[i] = (start - prev) / 1e3
        late[i] = (start - deadline) / 1e3
        work[i] = (end - start) / 1e3
        over = end - (deadline + period_ns)
        if over > 0:
            missed += over // period_ns + 1
        prev = start
        i = (i + 1) % size
    return i, missed


_ring = ring_ticks


def compile_ring() -> str:
    """LoopStats.record_ticks on ring_ticks compiled (~100 ticks: a few us, against ~60-180 us of
    numpy at a steady run's hand-off); where it does not compile, the Python function: the line."""
    global _ring
    from ..shared.jit import compile_kernel
    z = np.zeros(2)
    _ring, why = compile_kernel(ring_ticks, np.zeros((1, 3), dtype=np.int64), 1, 0, 0, 1, z, z.copy(), z.copy())
    return why


class LoopStats:
    """Ring buffers (last `size` cycles) plus running counters."""

    def __init__(self, period_ns: int, size: int = 20000):
        self.period_ns = period_ns
        self.size = size
        self.period = np.zeros(size)      # us, start-to-start
        self.late = np.zeros(size)        # us, start - deadline
        self.work = np.zeros(size)        # us
        self.i = 0
        self.cycles = 0
        self.missed = 0                   # deadlines skipped
        self.t_first = None
        self.t_last = None
        self._prev_start = None

    def record(self, start: int, deadline: int, end: int) -> None:
        i = self.i
        if self._prev_start is not None:
            self.period[i] = (start - self._prev_start) / 1e3
        else:
            self.period[i] = self.period_ns / 1e3
            self.t_first = start
        self.late[i] = (start - deadline) / 1e3
        self.work[i] = (end - start) / 1e3
        self._prev_start = start
        self.t_last = start
        self.i = (i + 1) % self.size
        self.cycles += 1

    def record_ticks(self, ticks) -> None:
        """Ticks a work ran itself on these deadlines (rows: start, deadline, end ns, int64),
        recorded as the loop records its own, its overruns' skipped deadlines counted
        (ring_ticks: compiled by compile_ring, a steady run's hand-off)."""
        n = len(ticks)
        if n == 0:
            return
        if self._prev_start is None:
            self.t_first = int(ticks[0, 0])
            prev = self.t_first - self.period_ns
        else:
            prev = self._prev_start
        self.i, missed = _ring(ticks, n, prev, self.i, self.period_ns, self.period, self.late, self.work)
        self.missed += missed
        self._prev_start = self.t_last = int(ticks[n - 1, 0])
        self.cycles += n

    def reset_window(self) -> None:
        self.i, self.cycles, self.missed = 0, 0, 0
        self.t_first = self.t_last = self._prev_start = None

    def summary(self) -> dict:
        n = min(self.cycles, self.size)
        if n < 2:
            return {"cycles": self.cycles, "rate_hz": 0.0}
        per, late, work = self.period[:n], self.late[:n], self.work[:n]
        span = (self.t_last - self.t_first) / 1e9 if self.t_last and self.t_first else 0.0
        return {
            "cycles": self.cycles,
            "missed": self.missed,
            "rate_hz": (self.cycles - 1) / span if span > 0 else 0.0,
            "target_hz": 1e9 / self.period_ns,
            "period_p50_us": float(np.percentile(per, 50)),
            "period_p99_us": float(np.percentile(per, 99)),
            "period_max_us": float(per.max()),
            "late_p50_us": float(np.percentile(late, 50)),
            "late_p99_us": float(np.percentile(late, 99)),
            "within_50us_pct": float(100.0 * np.mean(late <= 50.0)),
            "late_ticks": int(np.count_nonzero(late > 50.0)),
            "work_p50_us": float(np.percentile(work, 50)),
            "work_p99_us": float(np.percentile(work, 99)),
            "work_max_us": float(work.max()),
        }


@dataclass
class LoopOptions:
    spin_margin_us: float = 20.0      # busy-wait this long before each deadline (0 = sleep only)
    fifo_spin_margin_us: float | None = None   # the same when SCHED_FIFO was granted (None = spin_margin_us):
                                               # a real-time thread wakes on time and need not spin long
    timer_slack_ns: int = 1           # prctl timer slack for the loop thread (0 = leave as is)
    gc_mode: str = "freeze"           # "default" | "freeze" (freeze startup objects, raise thresholds) | "disable"
    switch_interval_us: float = 0.0   # sys.setswitchinterval (0 = leave CPython's 5 ms)
    sched_fifo: int = 0               # SCHED_FIFO priority for the loop thread (0 = no change)
    cpu: int = -1                     # pin the loop thread to a CPU (-1 = no change)

    def __post_init__(self):
        if self.gc_mode not in ("default", "freeze", "disable"):
            raise ValueError(f"loop.gc_mode: default|freeze|disable, got {self.gc_mode!r}")
        if self.spin_margin_us < 0:
            raise ValueError("loop.spin_margin_us must be >= 0")
        if self.fifo_spin_margin_us is not None and self.fifo_spin_margin_us < 0:
            raise ValueError("loop.fifo_spin_margin_us must be >= 0")


def apply_interpreter_options(o: LoopOptions) -> None:
    """The garbage collector mode and the GIL switch interval of a real-time thread's process."""
    if o.gc_mode == "freeze":
        gc.collect()
        gc.freeze()
        gc.set_threshold(50000, 50, 1000)
    elif o.gc_mode == "disable":
        gc.disable()
    if o.switch_interval_us > 0:
        sys.setswitchinterval(o.switch_interval_us * 1e-6)


def is_fifo() -> bool:
    """The calling thread runs under SCHED_FIFO."""
    return os.sched_getscheduler(0) == os.SCHED_FIFO


def apply_thread_options(o: LoopOptions, set_timer_slack=None) -> list[str]:
    """Everything LoopOptions sets, for the calling thread: timer slack (through
    ``set_timer_slack(ns) -> bool``, the ROS layer's ffi: Linux prctl), interpreter options,
    CPU affinity and SCHED_FIFO priority (as ros2_control's ``thread_priority``).  Returns notes
    for what could not be set (e.g. no permission for SCHED_FIFO: it runs at normal priority)."""
    notes = []
    if o.timer_slack_ns and set_timer_slack is not None and not set_timer_slack(o.timer_slack_ns):
        notes.append("timer slack not set")
    apply_interpreter_options(o)
    if o.cpu >= 0:
        try:
            os.sched_setaffinity(0, {o.cpu})
        except OSError as e:
            notes.append(f"affinity not set: {e}")
    if o.sched_fifo > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(o.sched_fifo))
        except OSError as e:
            notes.append(f"SCHED_FIFO priority {o.sched_fifo} not permitted ({e.strerror}): "
                         "the loop runs at normal priority")
        else:
            notes += raise_receive_threads(min(99, o.sched_fifo + 1))[1]
    return notes


# the middleware's threads that receive data (Fast DDS names them dds.shm.<port> / dds.udp.<port>):
# a loop that waits for a message waits for them too, so they run one above the loop's priority
# (they run briefly, and preempt the loop's own spin before its deadline)
RECEIVE_THREAD_PREFIXES = ("dds.shm.", "dds.udp.")


def raise_receive_threads(priority: int) -> tuple[int, list[str]]:
    """SCHED_FIFO `priority` for this process's middleware receive threads (the shared-memory
    watchdog excepted).  Returns (threads raised, notes)."""
    n, notes = 0, []
    for task in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{task}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        if not name.startswith(RECEIVE_THREAD_PREFIXES) or name.endswith(".wdog"):
            continue
        try:
            os.sched_setscheduler(int(task), os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except OSError as e:
            notes.append(f"{name}: SCHED_FIFO not permitted ({e.strerror})")
            break
    return n, notes


class OpQueue(queue.SimpleQueue):
    """Operations for a loop thread from other threads; each put also sets ``wake[0]`` (when
    given: an int64 array a compiled run of the loop reads every period, and ends on)."""

    wake = None

    def put(self, item, block=True, timeout=None):
        super().put(item, block, timeout)
        if self.wake is not None:
            self.wake[0] = 1


class DeadlineLoop:
    """Run ``work(start_ns)`` every ``period_s`` on absolute deadlines until ``stop()``.  A work
    may run further ticks itself on the same deadlines (a compiled run: ``self.deadline`` is the
    one it was called at, ``self.stats`` takes the ticks it completed) and return the (start,
    deadline) of the tick it ended in; the loop goes on from there."""

    def __init__(self, period_s: float, work, options: LoopOptions = LoopOptions(), name: str = "rt-loop",
                 set_timer_slack=None):
        self.period_ns = int(round(period_s * 1e9))
        self._set_timer_slack = set_timer_slack
        self.work = work
        self.opt = options
        self.name = name
        self.stats = LoopStats(self.period_ns)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.notes: list[str] = []
        self.error: BaseException | None = None

    def _setup_thread(self) -> None:
        self.notes += apply_thread_options(self.opt, self._set_timer_slack)

    def run(self) -> None:
        """The loop body (call in the thread that should own it)."""
        self._setup_thread()
        margin_us = self.opt.spin_margin_us
        if self.opt.fifo_spin_margin_us is not None and is_fifo():
            margin_us = self.opt.fifo_spin_margin_us
        self.spin_margin_us = margin_us
        period, margin = self.period_ns, int(margin_us * 1e3)
        stats, work, stop = self.stats, self.work, self._stop
        sleep = time.sleep
        deadline = _now() + period
        try:
            while not stop.is_set():
                rem = deadline - margin - _now()
                if rem > 0:
                    sleep(rem * 1e-9)
                while _now() < deadline:
                    pass
                start = _now()
                self.deadline = deadline
                last = work(start)
                end = _now()
                if last is not None:     # the work ran ticks of its own on these deadlines (recorded them): its last
                    start, deadline = last
                stats.record(start, deadline, end)
                deadline += period
                if end > deadline:                      # overran into the next slot(s): skip them
                    skipped = (end - deadline) // period + 1
                    stats.missed += skipped
                    deadline += skipped * period
        except BaseException as e:   # surfaced to the owner: a dead control loop must not be silent
            self.error = e
            raise

    def start(self) -> "DeadlineLoop":
        self._thread = threading.Thread(target=self.run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def thread(self) -> threading.Thread | None:
        """The loop's thread (None before start())."""
        return self._thread


def empty_loop_baseline(period_s: float, seconds: float, options: LoopOptions = LoopOptions()) -> dict:
    """The same deadline loop with no work: the machine's own limit, for side-by-side figures."""
    loop = DeadlineLoop(period_s, lambda t: None, options, name="empty-loop")
    loop.start()
    time.sleep(seconds)
    loop.stop()
    return loop.stats.summary()
