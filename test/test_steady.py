"""Steady periods (closed_loop/steady.py): one compiled call for the controller's tick and the
servo's period.  The oracle is the Python path (ControllerCore.tick, DeltaSim.step), run in
another closed loop from the same start: every period's samples row and the state at the end
must be the same bit for bit, through tracking, the 1 kHz checks and feedforward updates, a goal
check, an abort on a path tolerance and its stop, and a fault."""
import itertools
import subprocess
import sys
import time

import numpy as np
import pytest

from delta_control.closed_loop import steady_kernel as sk
from delta_control.closed_loop.lockstep import LockstepRunner, drive_report, submit_cartesian, submit_joint
from delta_control.closed_loop.steady import SteadyPeriods, status
from delta_control.control.controller_config import ControllerConfig
from delta_control.control.core import ControllerCore
from delta_control.control.trajectory import paper_line
from delta_control.model.robot import DeltaRobot
from delta_control.sim.gil_step import libc_clock_addresses
from delta_control.sim.servo_sim import DeltaSim, DriveConfig

ROBOT = DeltaRobot()
P = ROBOT.params
NAN3 = (np.nan,) * 3


def run_loop(cap: int = 64, ticks: int = 16, max_catchup: int = 10):
    """A steady run's loop state (L, T, its wake flag): 5 kHz, spinning the last 20 us."""
    L, flag, T = np.zeros(sk.L_SIZE, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros((ticks, 3), dtype=np.int64)
    L[sk.L_CLOCK], L[sk.L_SLEEP] = libc_clock_addresses()
    L[sk.L_WAKE], L[sk.L_CAP], L[sk.L_MAXCATCH] = flag.ctypes.data, cap, max_catchup
    L[sk.L_PERIOD], L[sk.L_MARGIN] = 200_000, 20_000
    return L, flag, T


def start_run(L, S, until: int) -> None:
    """The run's first tick now, one period due (the deadline loop's wait done)."""
    now = time.perf_counter_ns()
    steps = int(S.D[sk.D_STEPS])
    L[sk.L_START] = L[sk.L_DEADLINE] = now
    L[sk.L_T0] = now - (steps + 1) * L[sk.L_PERIOD]
    L[sk.L_UNTIL], L[sk.L_ROW], L[sk.L_DUE] = until, 0, 0


def closed_loop(steady: str, submit, periods: int, mode: str = "pid_ff", drive=DriveConfig(), poke=None,
                runs: bool = False, **cfg):
    """steady: "" (the Python path), "compiled" or "cpython" (the kernel run by CPython); runs:
    the steady periods as steady runs on the wall clock's deadlines (sk.steady_run), not one call
    each.  The rows ComposedCycle records, in the order it records them; the end state."""
    tr = paper_line("x", center=P.home)
    _, p, _, _ = tr.sample_uniform(1000)
    sim = DeltaSim(P, "full", drive, home=p[0])
    core = ControllerCore(ROBOT, ControllerConfig(mode=mode, **cfg))
    run = LockstepRunner(sim, core)
    assert run.enable()[0]
    run.run(50, record=False)
    S = SteadyPeriods(core, sim, compiled=steady == "compiled") if steady else None
    rows, buf = [], np.zeros((5, sk.ROW_WIDTH))
    L, _, T = run_loop()
    big = np.zeros((int(L[sk.L_CAP]), sk.ROW_WIDTH))
    ok, msg = submit(core, sim)
    assert ok, msg
    i = 0
    while i < periods:
        if poke is not None:
            poke(i, sim, core, S)
        if S is not None and S.armed:
            if runs:
                start_run(L, S, int(S.D[sk.D_STEPS]) + periods - i)
                code = S.run(big, L, T)
                n = int(L[sk.L_ROW])
                rows.extend(big[:n, :19].copy())
                i += n
                if i == periods or (code == sk.RUN_END and (n == L[sk.L_CAP] or L[sk.L_TICKS] == len(T))):
                    continue
            elif S.period(buf, i % 5) == sk.RAN:
                rows.append(buf[i % 5, :19].copy())
                i += 1
                continue
            S.settle()
        fb = sim.feedback()
        core.set_drives(drive_report(sim))
        now = sim.t
        tau = core.tick(now, fb.position, fb.velocity, fb.t)
        if tau is not None:
            sim.command(tau)
        if core.wants_drives_off and sim.drives.state == "enabled":
            sim.disable()
        c = core.command
        r = c.last_des[0] if tau is not None and c.last_des[0] is not None else NAN3
        rows.append(np.array([fb.t, *fb.position, *fb.velocity, *fb.effort, *(tau if tau is not None else NAN3),
                              *r, *c.feedforward.ff]))
        sim.step()
        i += 1
        if S is not None:
            S.arm(now)
    if S is not None:
        S.settle()
    pid, ff = core.command.pid, core.command.feedforward
    end = dict(state=core.state, reason=core.reason, result=core.result, ticks=core.ticks, t=sim.t, steps=sim.steps,
               qpos=sim.data.qpos.tolist(), qvel=sim.data.qvel.tolist(), drives=sim.drives.state,
               fault=sim.drives.fault_reason, accepted=sim.drives.accepted, enc=sim._enc, last_tau=sim._last_tau,
               pid=pid._S.tolist(), ff=(ff.ff, ff._next, ff._k, ff._next_k), slots=(core.supervisor._slot,
               core.constraints.slot), last_cmd=core._last_cmd_t, last=(core.command.last_tau, core.command.last_u),
               aborted=core.constraints.aborted, reached=core.constraints.goals_reached)
    return np.array(rows), end, S


def line(core, sim, start=0.0013):
    t, p, v, a = paper_line("x", center=P.home).sample_uniform(1000)
    return submit_cartesian(core, t, p, v, a, now=sim.t + start)


def assert_same(a, b):
    ra, ea, _ = a
    rb, eb, _ = b
    assert ra.shape == rb.shape
    assert np.array_equal(ra, rb, equal_nan=True), f"first differing period {np.where(~np.all((ra == rb) | np.isnan(ra), axis=1))[0][:1]}"
    assert ea == eb


def test_the_kernel_is_compiled_here():
    assert "compiled by numba" in status(), status()       # make venv installs numba


@pytest.mark.parametrize("mode", ["pid_ff", "pid"])
def test_steady_periods_record_the_python_paths_rows_bit_for_bit_through_a_line_and_its_goal_check(mode):
    """The paper's 7 m/s line, started off the 1 kHz grid (its feedforward updates fall between
    two slots), then HOLD and the goal check: every period's row and the end state equal."""
    ref = closed_loop("", line, 6000, mode)
    fast = closed_loop("compiled", line, 6000, mode)
    assert_same(ref, fast)
    S = fast[2]
    assert S.total > 0.95 * 6000, (S.total, S.fallbacks)
    assert fast[1]["result"] == "SUCCESSFUL" and fast[1]["reached"] == 1
    assert S.fallbacks[sk.NEW_SLOT] > 0 and S.fallbacks[sk.REFERENCE_END] == 1     # the goal check, the end: Python's


@pytest.mark.parametrize("mode", ["pid_ff", "pid"])
def test_steady_runs_on_the_wall_clocks_deadlines_record_the_same_rows_as_single_periods(mode):
    """sk.steady_run (the periods on their deadlines, ticks and catch-up of its own) against one
    call per period: the same rows and end state through the line, its end and the goal check."""
    ref = closed_loop("compiled", line, 6000, mode)
    fast = closed_loop("compiled", line, 6000, mode, runs=True)
    assert_same(ref, fast)
    assert fast[2].total > 0.95 * 6000, (fast[2].total, fast[2].fallbacks)


def test_the_run_by_cpython_equals_the_compiled_one():
    assert_same(closed_loop("cpython", line, 1500, runs=True), closed_loop("compiled", line, 1500, runs=True))


def test_the_kernel_run_by_cpython_equals_the_compiled_one():
    assert_same(closed_loop("cpython", line, 3000), closed_loop("compiled", line, 3000))


def test_a_joint_trajectory_steady_between_its_feedforward_updates():
    """A joint reference: the model term M(q_d) q_dd + h is the Python path's (FF_UPDATE), the
    periods between are steady."""
    q0 = ROBOT.inverse_kinematics(np.array(paper_line("x", center=P.home).sample_uniform(1000)[1][0]))

    def joint(core, sim):
        t = np.linspace(0.0, 0.4, 81)
        q = q0[None, :] + 0.05 * np.sin(np.pi * t / 0.4)[:, None] ** 2 * np.array([1.0, -0.5, 0.3])
        return submit_joint(core, t, q, now=sim.t + 0.0007)
    ref, fast = closed_loop("", joint, 2500), closed_loop("compiled", joint, 2500)
    assert_same(ref, fast)
    assert fast[2].fallbacks[sk.FF_UPDATE] > 0 and fast[2].total > 0.7 * 2500


def test_a_path_tolerance_crossed_mid_line_aborts_as_on_the_python_path_and_its_stop_runs_steady():
    """A tight path tolerance: the period that crosses it is the Python path's (CHECK), which
    aborts the line and stops on its path; the stop's periods are steady again."""
    tight = dict(joint_trajectory_tolerance=(0.0004, 0.0004, 0.0004))
    ref = closed_loop("", line, 3000, **tight)
    fast = closed_loop("compiled", line, 3000, **tight)
    assert_same(ref, fast)
    assert fast[1]["aborted"] == 1 and fast[1]["result"] == "PATH_TOLERANCE_VIOLATED", fast[1]
    assert fast[2].fallbacks[sk.CHECK] >= 1


def test_a_push_that_trips_supervision_in_a_steady_run_faults_as_on_the_python_path():
    """A shove on the arm (an external torque in MuJoCo) while holding: the following error
    grows until supervision trips - the same period, the same controlled stop, the same FAULT."""
    def shove(i, sim, core, S):
        if 200 <= i < 600:
            sim.data.qfrc_applied[sim.mj.arm_v[0]] = 400.0
        elif i == 600:
            sim.data.qfrc_applied[:] = 0.0

    def hold(core, sim):
        return True, ""
    ref = closed_loop("", hold, 3000, poke=shove)
    fast = closed_loop("compiled", hold, 3000, poke=shove)
    assert_same(ref, fast)
    assert fast[1]["state"] in ("FAULT", "STOPPING"), fast[1]
    assert fast[2].fallbacks[sk.CHECK] >= 1 and fast[2].total > 100


def test_without_numba_every_period_runs_on_the_python_path_and_says_so():
    out = subprocess.run([sys.executable, "-c", "from delta_control.closed_loop.steady import status; print(status())"],
                         capture_output=True, text=True, env={"DELTA_CONTROL_JIT": "0", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "DELTA_CONTROL_JIT=0: every period on the Python path"


def test_the_state_topics_are_idle_exactly_where_publish_due_publishes_nothing():
    """StateTopics.idle_at and next_busy (how long a steady run may last) against publish_due
    itself, over every phase of several rates."""
    from types import SimpleNamespace

    from delta_control.ros.controller.state_topics import StateTopics
    cases = ((50, 100, 2), (1, 1, 1), (2, 4, 3), (3, 0, 0), (5, 3, 1), (50, 20, 30), (7, 9, 0))
    for (dec, slow_dec, n_slow), spread in itertools.product(cases, (True, False)):
        st = object.__new__(StateTopics)
        st.spread = spread
        sent = []
        cmd = SimpleNamespace(last_tau=(0.0,) * 3, last_des=(None, None), last_acc=(0.0,) * 3,
                              feedforward=SimpleNamespace(ff=(0.0,) * 3))
        core = SimpleNamespace(command=cmd, state="HOLD", snapshot=lambda: None, robot=None, admission=None)
        st.loop = SimpleNamespace(cfg=SimpleNamespace(update_rate=5000), shell=SimpleNamespace(state_decimation=dec),
                                  fb=([0.0] * 3, [0.0] * 3, 0.0), sim_stamp=SimpleNamespace(sec=0, nanosec=0),
                                  core=core, now=0.0)
        st.out = lambda pub, job: sent.extend(job())     # (the outbox's job: the messages it makes)
        st.slow_decimation = slow_dec
        st.slow = [lambda s, i=i: [(f"slow{i}", b"")] for i in range(n_slow)]
        st._states = lambda phase, s, out: out.append(phase)
        busy = []
        for tick in range(400):
            sent.clear()
            stamp = tick / 5000
            st.publish_due(stamp)
            assert st.idle_at(stamp) == (not sent), (dec, slow_dec, tick, sent)
            busy.append(bool(sent))
        for tick in range(300):          # next_busy: the first busy tick from here, by arithmetic
            assert st.next_busy(tick) == next(t for t in range(tick, 400) if busy[t]), (dec, slow_dec, n_slow, tick)
        if not spread:                   # together: only on the first period of a slot
            assert busy == [t % dec == 0 or (n_slow > 0 and slow_dec > 0 and t % slow_dec == 0) for t in range(400)]


def test_a_new_reference_with_the_same_start_time_is_planned_anew_not_compared_by_its_arrays():
    """The plan is kept per reference by identity: a second reference with the same t0 (a stamped
    trajectory sent twice) once made arm compare two References with ==, whose arrays raise."""
    from dataclasses import replace
    _, end, S = closed_loop("compiled", line, 200)
    core, sim = S.core, S.sim
    assert core.state == "TRACKING" and S.arm(sim.t - sim.period) and S.C[sk.C_N] == core.ref.n
    S.settle()
    old = core.ref
    core.ref = replace(old, q=old.q[:-7], qd=old.qd[:-7], qdd=old.qdd[:-7], p=old.p[:-7], pd=old.pd[:-7],
                       pdd=old.pdd[:-7])
    assert core.ref.t0 == old.t0
    assert S.arm(sim.t - sim.period)
    assert S.C[sk.C_N] == old.n - 7 and S._R.shape == (old.n - 7, 18)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")     # (CPython: numpy scalars give NaN)
def test_a_division_by_zero_in_the_kernels_checks_leaves_the_period_to_the_python_path(compiled):
    """FK with no solution that divides by zero (here: constants of a degenerate robot) raises
    inside the compiled kernel (a NaN distance on CPython) before it changes anything; the period
    is the Python path's (CHECK), the loop thread goes on."""
    _, end, S = closed_loop("compiled" if compiled else "cpython", line, 200)
    sim = S.sim
    assert S.arm(sim.t - sim.period)
    S._K = np.zeros_like(S._K)
    S.C[sk.C_SUPSLOT] = -1.0                   # the Cartesian check is due in this period
    D0, C0 = S.D.copy(), S.C.copy()
    assert S.period(np.zeros((5, sk.ROW_WIDTH)), 0) == sk.CHECK
    assert np.array_equal(S.D, D0) and np.array_equal(S.C, C0) and sim.t == D0[sk.D_T]
    L, _, T = run_loop()
    start_run(L, S, int(S.D[sk.D_STEPS]) + 100)
    assert S.run(np.zeros((64, sk.ROW_WIDTH)), L, T) == sk.CHECK        # the same inside a run: where it stopped is in L
    assert L[sk.L_ROW] == 0 and L[sk.L_DUE] == 1 and np.array_equal(S.D, D0) and np.array_equal(S.C, C0)


def armed_after(periods: int = 200):
    """A SteadyPeriods armed in HOLD after the line's approach (the compiled kernel)."""
    _, _, S = closed_loop("compiled", line, periods)
    assert S.arm(S.sim.t - S.sim.period)
    return S


@pytest.mark.parametrize("compiled", [True, False])
def test_a_periods_row_carries_the_platform_it_started_from_and_the_reference_sample_it_commanded(compiled):
    """Past the samples row: the platform as DeltaSim.platform_position reads it at the period's
    start (the observers'), the reference's sample admission.sample_index plays then and its
    velocity (the state topics'); in HOLD the held point's: sample 0, at rest."""
    from delta_control.control.admission import sample_index
    _, _, S = closed_loop("compiled" if compiled else "cpython", line, 300)
    sim, core = S.sim, S.core
    rows = np.zeros((5, sk.ROW_WIDTH))
    for _ in range(3):
        assert core.state == "TRACKING" and S.arm(sim.t - sim.period)
        p, t = sim.platform_position(), sim.t
        assert S.period(rows, 0) == sk.RAN
        k = sample_index(core.ref.t0, t, core.cfg.update_rate, core.ref.n)
        assert rows[0, sk.ROW_PLAT:sk.ROW_PLAT + 3].tolist() == p.tolist() != sim.platform_position().tolist()
        assert rows[0, sk.ROW_K] == k > 0 and rows[0, sk.ROW_VREF:sk.ROW_VREF + 3].tolist() == core.ref.qd[k].tolist()
        S.settle()
    _, _, S = closed_loop("compiled" if compiled else "cpython", line, 4000)
    assert S.core.state == "HOLD" and S.arm(S.sim.t - S.sim.period) and S.period(rows, 1) == sk.RAN
    assert rows[1, sk.ROW_K] == 0 and rows[1, sk.ROW_VREF:sk.ROW_VREF + 3].tolist() == [0.0] * 3
    assert S.period(np.zeros((5, 19)), 0) == sk.CHECK       # (a row too narrow: the Python path's, nothing written)


@pytest.mark.parametrize("how", ["compiled", "cpython", "run"])
def test_idle_periods_record_the_python_paths_rows_and_end_state_bit_for_bit_with_the_drives_disabled(how):
    """IDLE_MODE (no controller commanding, the drives disabled, the brakes on): DeltaSim.step's
    period and the row ComposedCycle records without an answer (NaN command, reference and
    feedforward), period by period or as a run on the wall clock's deadlines."""
    def sim():
        s = DeltaSim(P, "full", DriveConfig(), home=P.home)
        s.data.qvel[s.mj.arm_v] = (3.0, -2.0, 1.0)          # (moving against the brakes)
        s.step()
        assert s.drives.state == "disabled" and s.drives.brake_engaged
        return s
    n = 300
    a, b = sim(), sim()
    want = []
    for _ in range(n):
        fb = a.feedback()
        want.append([fb.t, *fb.position, *fb.velocity, *fb.effort, *(np.nan,) * 9])
        a.step()
    S = SteadyPeriods(None, b, compiled=how != "cpython")
    assert S.arm_idle()
    rows = np.zeros((n, sk.ROW_WIDTH))
    if how == "run":
        L, _, T = run_loop(cap=n, ticks=n + 1)
        start_run(L, S, int(S.D[sk.D_STEPS]) + n)
        assert S.run(rows, L, T) == sk.RUN_END and L[sk.L_ROW] == n
    else:
        for i in range(n):
            assert S.period(rows, i) == sk.RAN
    assert S.settle() == n
    assert np.array_equal(rows[:, :19], np.array(want), equal_nan=True)
    assert (b.t, b.steps, b._enc, b._last_tau, b.data.qpos.tolist(), b.data.qvel.tolist()) == \
        (a.t, a.steps, a._enc, a._last_tau, a.data.qpos.tolist(), a.data.qvel.tolist())
    assert np.abs(np.diff(np.array(want)[:, 1:4], axis=0)).max() > 0          # (the arm moved: not a trivial case)
    b.enable()
    assert not S.arm_idle()                               # (the drives enabled: not idle)


def test_an_operation_queued_while_a_run_goes_on_ends_it_before_its_next_period():
    """OpQueue.put (another thread's operation: a stop, a new target, the drives disabled) sets
    the wake flag; the run reads it every period and returns, the rest of its tick left to the
    Python path; queued before the run, not one period runs."""
    import threading

    from delta_control.control.rt_loop import OpQueue
    S = armed_after()
    L, flag, T = run_loop(cap=10_000_000 // 200, ticks=60_000)
    big = np.zeros((int(L[sk.L_CAP]), sk.ROW_WIDTH))
    ops = OpQueue()
    ops.wake = flag
    ops.put(lambda: None)
    start_run(L, S, int(S.D[sk.D_STEPS]) + 50_000)        # (10 s of periods)
    D0 = S.D.copy()
    assert S.run(big, L, T) == sk.RUN_END and L[sk.L_ROW] == 0 and L[sk.L_DUE] == 1 and np.array_equal(S.D, D0)
    flag[0] = 0

    def operator():
        while L[sk.L_ROW] < 100:          # the run is under way (the GIL is not held by it)
            time.sleep(0.001)
        ops.put(lambda: None)
        seen.append(int(L[sk.L_ROW]))
    seen = []
    th = threading.Thread(target=operator)
    th.start()
    code = S.run(big, L, T)
    th.join()
    n = int(L[sk.L_ROW])
    assert code == sk.RUN_END and L[sk.L_DUE] >= 1
    assert 100 <= seen[0] <= n < 50_000 and S.D[sk.D_STEPS] == D0[sk.D_STEPS] + n


def test_a_runs_ticks_keep_the_deadline_loops_rules():
    """Each tick on a deadline a whole number of periods after the first, started at or after
    it; an overrun skips the deadlines it covered; more periods due than max_catchup are dropped
    from sim time (its origin moves on) and each tick runs max_catchup of them."""
    S = armed_after()
    L, _, T = run_loop(cap=400, ticks=400)
    start_run(L, S, int(S.D[sk.D_STEPS]) + 300)
    assert S.run(np.zeros((400, sk.ROW_WIDTH)), L, T) == sk.RUN_END
    n = int(L[sk.L_TICKS])
    start, deadline, end = T[:n].T
    p = L[sk.L_PERIOD]
    assert n >= 2 and np.all((deadline - deadline[0]) % p == 0) and np.all(np.diff(deadline) > 0)
    assert np.all(start >= deadline) and np.all(end >= start)
    S2 = armed_after()
    L, _, T = run_loop(cap=400, ticks=400, max_catchup=3)
    start_run(L, S2, int(S2.D[sk.D_STEPS]) + 300)
    L[sk.L_PERIOD] = 1000                                  # 1 us periods: every tick is behind
    t0 = int(L[sk.L_T0])
    assert S2.run(np.zeros((400, sk.ROW_WIDTH)), L, T) == sk.RUN_END
    ticks = int(L[sk.L_TICKS])
    assert int(L[sk.L_ROW]) == 300 == 3 * (ticks + 1) and L[sk.L_DROPPED] > 0
    _, deadline, end = T[:ticks].T
    assert np.all(deadline[1:] > end[:-1]) and np.all((deadline - deadline[0]) % 1000 == 0)   # every tick overran
    assert L[sk.L_T0] == t0 + L[sk.L_DROPPED] * 1000
    assert L[sk.L_CATCHUP] == 2 * (ticks + 1) and L[sk.L_DUE] == 0     # (the count reached at the last tick's end:
    assert L[sk.L_DEADLINE] == deadline[-1] + 1000 * ((end[-1] - deadline[-1]) // 1000 + 1)   # the caller's to record)
    S3 = armed_after()                    # the count reached inside a tick: the rest of it left to the Python path
    L, _, T = run_loop(cap=400, ticks=400, max_catchup=3)
    start_run(L, S3, int(S3.D[sk.D_STEPS]) + 301)
    L[sk.L_PERIOD] = 1000
    assert S3.run(np.zeros((400, sk.ROW_WIDTH)), L, T) == sk.RUN_END
    assert int(L[sk.L_ROW]) == 301 == 3 * int(L[sk.L_TICKS]) + 1 and L[sk.L_DUE] == 2
