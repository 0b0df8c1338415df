"""The loop thread's scheduling options: SCHED_FIFO for the loop and the middleware's receive
threads where the host permits it, a note naming what could not be set where it does not."""
import ctypes
import os
import threading

import pytest

from delta_control.control import rt_loop
from delta_control.control.rt_loop import LoopOptions, apply_thread_options, raise_receive_threads

PR_SET_NAME = 15


def _named_thread(name: str):
    """A thread whose OS name (/proc/.../comm) is `name`, parked until released; returns
    (native id, release)."""
    ready, release, box = threading.Event(), threading.Event(), {}

    def body():
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_NAME, name.encode(), 0, 0, 0)
        box["tid"] = threading.get_native_id()
        ready.set()
        release.wait(10)
    threading.Thread(target=body, daemon=True).start()
    assert ready.wait(5)
    return box["tid"], release


def _fifo_permitted() -> bool:
    try:
        tid, release = _named_thread("probe")
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(1))
        release.set()
        return True
    except OSError:
        release.set()
        return False


def _in_thread(fn):
    box = {}
    t = threading.Thread(target=lambda: box.update(r=fn(), policy=os.sched_getscheduler(0),
                                                   prio=os.sched_getparam(0).sched_priority))
    t.start()
    t.join(5)
    return box


def test_receive_threads_run_one_above_the_loop_and_the_watchdog_is_left_alone():
    rx, rel_rx = _named_thread("dds.shm.50163")
    wd, rel_wd = _named_thread("dds.shm.wdog")
    other, rel_o = _named_thread("worker")
    try:
        box = _in_thread(lambda: apply_thread_options(LoopOptions(sched_fifo=20, timer_slack_ns=0,
                                                                  gc_mode="default")))
        if _fifo_permitted():
            assert box["r"] == [] and (box["policy"], box["prio"]) == (os.SCHED_FIFO, 20)
            assert (os.sched_getscheduler(rx), os.sched_getparam(rx).sched_priority) == (os.SCHED_FIFO, 21)
        else:
            assert any("SCHED_FIFO priority 20 not permitted" in n for n in box["r"]), box["r"]
            assert box["policy"] == os.SCHED_OTHER
        assert os.sched_getscheduler(wd) == os.SCHED_OTHER
        assert os.sched_getscheduler(other) == os.SCHED_OTHER
    finally:
        for r in (rel_rx, rel_wd, rel_o):
            r.set()


def test_a_host_that_refuses_sched_fifo_gets_a_note_and_normal_priority(monkeypatch):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(rt_loop.os, "sched_setscheduler", refuse)
    box = _in_thread(lambda: apply_thread_options(LoopOptions(sched_fifo=50, timer_slack_ns=0, gc_mode="default")))
    assert box["policy"] == os.SCHED_OTHER
    assert box["r"] == ["SCHED_FIFO priority 50 not permitted (Operation not permitted): "
                        "the loop runs at normal priority"]
    rx, release = _named_thread("dds.udp.7001")
    try:
        n, notes = raise_receive_threads(51)
        assert n == 0 and notes and "dds." in notes[0] and "not permitted" in notes[0]
    finally:
        release.set()


def test_priority_zero_changes_nothing():
    box = _in_thread(lambda: apply_thread_options(LoopOptions(sched_fifo=0, timer_slack_ns=0, gc_mode="default")))
    assert box["r"] == [] and box["policy"] == os.SCHED_OTHER


def test_the_fifo_spin_margin_applies_only_where_fifo_was_granted(monkeypatch):
    """A real-time thread wakes on time and spins 20 us; a normal one keeps its longer margin."""
    def margin(opts):
        loop = rt_loop.DeadlineLoop(1e-3, lambda _t: None, opts)
        loop.start()
        loop.stop()
        return loop.spin_margin_us
    base = dict(spin_margin_us=150.0, fifo_spin_margin_us=20.0, timer_slack_ns=0, gc_mode="default")
    assert margin(LoopOptions(sched_fifo=0, **base)) == 150.0
    assert margin(LoopOptions(sched_fifo=30, **base)) == (20.0 if _fifo_permitted() else 150.0)
    monkeypatch.setattr(rt_loop.os, "sched_setscheduler", lambda *_a: (_ for _ in ()).throw(PermissionError(1, "no")))
    assert margin(LoopOptions(sched_fifo=30, **base)) == 150.0


def test_a_work_that_runs_ticks_of_its_own_hands_the_loop_its_last_tick():
    """DeadlineLoop: a work may run further ticks on the same deadlines (a compiled steady run),
    record them (LoopStats.record_ticks, overruns' skipped deadlines counted) and return the
    tick it ended in; the loop records that one and goes on one period after its deadline."""
    import numpy as np

    from delta_control.control.rt_loop import DeadlineLoop, OpQueue
    P = 1_000_000
    calls = []
    loop = None

    def work(start):
        calls.append((start, loop.deadline))
        if len(calls) == 2:              # "ran" 3 ticks itself; the third overran 2.5 periods
            d = loop.deadline
            loop.stats.record_ticks(np.array([[start, d, start + 10], [d + P, d + P, d + P + 10],
                                              [d + 2 * P, d + 2 * P, d + 2 * P + int(2.5 * P)]]))
            return d + 5 * P, d + 5 * P
        if len(calls) == 4:
            loop._stop.set()
        return None
    loop = DeadlineLoop(P / 1e9, work, LoopOptions(spin_margin_us=0, gc_mode="default"))
    loop.run()
    assert [d - calls[0][1] for _, d in calls] == [0, P, 7 * P, 8 * P]     # on from the returned tick
    assert loop.stats.cycles == 1 + 3 + 1 + 1 + 1 and loop.stats.missed >= 2
    q, flag = OpQueue(), np.zeros(1, dtype=np.int64)
    q.put(1)
    assert flag[0] == 0
    q.wake = flag
    q.put(2)
    assert flag[0] == 1 and q.get_nowait() == 1 and q.get_nowait() == 2


def test_record_ticks_records_as_one_record_per_tick_across_the_ring_end():
    """LoopStats.record_ticks (a steady run's ticks at once) against record() tick by tick, the
    overruns' skipped deadlines counted the same, the ring wrapping around in the middle."""
    import numpy as np

    from delta_control.control.rt_loop import LoopStats
    P = 200_000
    rng = np.random.default_rng(7)
    d = np.cumsum(P * rng.integers(1, 4, 50)) + 10 ** 12
    start = d + rng.integers(0, 30_000, 50)
    ticks = np.c_[start, d, start + rng.integers(5_000, 3 * P, 50)].astype(np.int64)
    a, b = LoopStats(P, size=32), LoopStats(P, size=32)
    for s, dl, e in ticks[:20].tolist():
        a.record(s, dl, e)
        b.record(s, dl, e)
    a.record_ticks(ticks[20:])
    for s, dl, e in ticks[20:].tolist():
        b.record(s, dl, e)
        if e > dl + P:
            b.missed += (e - dl - P) // P + 1
    assert a.missed == b.missed > 0 and (a.i, a.cycles, a.t_first, a.t_last) == (b.i, b.cycles, b.t_first, b.t_last)
    for x, y in ((a.period, b.period), (a.late, b.late), (a.work, b.work)):
        assert np.array_equal(x, y)
    c = LoopStats(P, size=32)                 # the first ticks of all
    c.record_ticks(ticks[:3])
    assert c.period[0] == P / 1e3 and c.t_first == ticks[0, 0] and c.cycles == 3


def test_the_compiled_ring_records_the_ticks_as_the_python_one():
    """ring_ticks compiled (compile_ring: what a steady run's hand-off calls) against the same
    source in Python, on ticks with overruns, across the ring's end."""
    import numpy as np

    from delta_control.control import rt_loop
    pytest.importorskip("numba")
    fn = rt_loop.ring_ticks
    assert rt_loop.compile_ring().startswith("compiled by numba")
    P = 200_000
    rng = np.random.default_rng(3)
    d = np.cumsum(P * rng.integers(1, 4, 90)) + 10 ** 12
    start = d + rng.integers(0, 30_000, 90)
    ticks = np.c_[start, d, start + rng.integers(5_000, 3 * P, 90)].astype(np.int64)
    rings = [[np.full(64, -1.0) for _ in range(3)] for _ in range(2)]
    got = [f(ticks, 90, int(ticks[0, 0]) - P, 50, P, *r) for f, r in zip((fn, rt_loop._ring), rings)]
    assert got[0] == got[1] and got[0][0] == (50 + 90) % 64 and got[0][1] > 0
    assert rt_loop._ring is not fn
    for x, y in zip(*rings):
        assert np.array_equal(x, y)
