"""Model benchmark: single-sample IK and the full IK + rates + accelerations + dynamics pipeline
(the paper's < 0.04 ms claim), batch throughput, MuJoCo's mj_inverse on the closed chain, and
the 5 kHz loop's own numerics per tick (the PID compiled and on its Python path, the drive model)."""
import time

import mujoco
import numpy as np

from delta_control.sim.mjcf import MjDelta
from delta_control.model.robot import DeltaRobot

from .common import machine, per_call_us, table


def run():
    from delta_control.model.compiled import status
    from delta_control.model.fastpath import FastDelta
    r = DeltaRobot()
    f = r.fast                                   # compiled where numba is (model/compiled.py)
    py = FastDelta(r.params)                     # the same kernels in CPython: the plain-Python reference
    p, v, a = (0.05, -0.03, 0.33), (1.0, 2.0, -0.5), (30.0, -20.0, 10.0)
    th = f.inverse_dynamics(p, v, a)
    rows = []
    pn, vn, an = np.array(p), np.array(v), np.array(a)
    # side by side, in one run: Python path, compiled path, the public call on numpy (3,) inputs
    for what, ref_fn, fast_fn, public in (
            ("IK, one sample (Eqs 4-5)", lambda: py.ik(*p), lambda: f.ik(*p), lambda: r.inverse_kinematics(pn)),
            ("IK + rates + accel + inverse dynamics, one sample (Eqs 4-21)", lambda: py.inverse_dynamics(p, v, a),
             lambda: f.inverse_dynamics(p, v, a), lambda: r.inverse_dynamics(pn, vn, an)),
            ("FK, one sample", lambda: py.fk(*th[0]), lambda: f.fk(*th[0]), None)):
        m_ref, q_ref = per_call_us(ref_fn, 100000)
        m, q = per_call_us(fast_fn, 100000)
        rows.append((f"{what}: Python path (the reference)", f"{m_ref:.2f}", f"{q_ref:.2f}", "1.00"))
        rows.append((f"{what}: {'compiled' if f.compiled else 'Python (no numba)'}", f"{m:.2f}", f"{q:.2f}",
                     f"{m / m_ref:.2f}"))
        if public is not None:
            m_ref2, _ = per_call_us(ref_fn, 100000)
            m, q = per_call_us(public, 100000)
            rows.append((f"{what}: public DeltaRobot call, numpy (3,) inputs", f"{m:.2f}", f"{q:.2f}",
                         f"{m / (0.5 * (m_ref + m_ref2)):.2f}"))
    m, q = per_call_us(lambda: f.joint_space(th[0], th[1]), 50000)
    rows.append(("FK + M(theta) + h(theta, theta_dot), one sample (Python)", f"{m:.2f}", f"{q:.2f}", ""))
    P = np.array([p]); V = np.array([v]); A = np.array([a])
    m, q = per_call_us(lambda: r.inverse_dynamics(P, V, A), 5000)
    rows.append(("same pipeline through the numpy batch path, N = 1", f"{m:.2f}", f"{q:.2f}", ""))
    for variant in ("simplified", "full"):
        sim = MjDelta(r.params, variant)
        sim.set_configuration(np.array(th[0]), np.array(p))
        mujoco.mj_forward(sim.model, sim.data)
        sim.data.qacc[:] = 1.0
        m, q = per_call_us(lambda: mujoco.mj_inverse(sim.model, sim.data), 50000)
        rows.append((f"MuJoCo mj_inverse, closed chain ({variant}, nv={sim.model.nv})", f"{m:.2f}", f"{q:.2f}", ""))
    table(f"Model, single sample ({machine()}; {status()}); paper: < 40 us compiled on a 2.16 GHz dual core",
          ["call", "median us", "p99 us", "x the Python reference"], rows)
    rows = []
    rng = np.random.default_rng(0)
    for n in (1000, 100000):
        Pb = np.c_[rng.uniform(-0.15, 0.15, (n, 2)), rng.uniform(0.26, 0.45, n)]
        Vb, Ab = rng.normal(0, 2, (n, 3)), rng.normal(0, 60, (n, 3))
        reps = 200 if n == 1000 else 10
        for _ in range(3):
            r.inverse_dynamics(Pb, Vb, Ab)          # warm-up
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            r.inverse_dynamics(Pb, Vb, Ab)
            ts.append(time.perf_counter() - t0)
        med = float(np.median(ts))
        rows.append((f"inverse dynamics batch, N = {n}", f"{med * 1e3:.2f}", f"{n / med:.3g}"))
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            r.inverse_kinematics(Pb)
            ts.append(time.perf_counter() - t0)
        med = float(np.median(ts))
        rows.append((f"IK batch, N = {n}", f"{med * 1e3:.2f}", f"{n / med:.3g}"))
    table("Model, batches (vectorised numpy)", ["call", "median ms", "samples/s"], rows)
    loop_numerics()


def loop_numerics():
    """Per tick, side by side: the PID (control/pid.py's pid3 compiled by numba, and the same
    function in CPython: the reference), the drive model's period (plain Python) and, for scale,
    MuJoCo's two substeps of a servo period."""
    from delta_control.control.pid import JointPID, PidGains, status
    from delta_control.sim.servo_sim import DeltaSim
    g = (PidGains(3000.0, 60000.0, 20.0, 20.0, 60.0, 2e-4),) * 3
    fast, ref = JointPID(g, 2e-4), JointPID(g, 2e-4, compiled=False)
    qr, vr, q, v = [0.1, -0.2, 0.3], [1.0, 0.5, -0.2], (0.1001, -0.2002, 0.2999), [0.9, 0.4, -0.1]
    m_ref, q_ref = per_call_us(lambda: ref.update(qr, vr, q, v), 100000)
    m, q99 = per_call_us(lambda: fast.update(qr, vr, q, v), 100000)
    rows = [("PID tick, 3 joints: Python path (the reference)", f"{m_ref:.2f}", f"{q_ref:.2f}", "1.00"),
            (f"PID tick, 3 joints: {'compiled' if fast.compiled else 'Python (no numba)'}", f"{m:.2f}", f"{q99:.2f}",
             f"{m / m_ref:.2f}")]
    sim = DeltaSim(DeltaRobot().params)
    sim.enable()
    sim.command((0.1, 0.2, 0.3))
    d = sim.drives
    m, q99 = per_call_us(lambda: (d.torque(sim.t), d.encoder((0.1, 0.2, 0.3), (0.0, 0.0, 0.0))), 100000)
    rows.append(("drive model's period: watchdog, current loop, encoder (plain Python)", f"{m:.2f}", f"{q99:.2f}", ""))
    m, q99 = per_call_us(lambda: mujoco.mj_step(sim.model, sim.data, 2), 20000)
    rows.append(("MuJoCo mj_step, the period's 2 substeps (full variant)", f"{m:.2f}", f"{q99:.2f}", ""))
    rows += whole_periods()
    table(f"The 5 kHz loop's numerics, per tick ({machine()}; PID {status()})",
          ["call", "median us", "p99 us", "x the Python reference"], rows)


def whole_periods():
    """A whole servo period holding at home: the Python path (ControllerCore.tick, the drives'
    command, DeltaSim.step) and the same period as one compiled call (closed_loop/steady.py)."""
    import numpy as np

    from delta_control.closed_loop.lockstep import LockstepRunner
    from delta_control.closed_loop.steady import SteadyPeriods
    from delta_control.control.controller_config import ControllerConfig
    from delta_control.control.core import ControllerCore
    from delta_control.sim.servo_sim import DeltaSim
    robot = DeltaRobot()
    out = []
    for steady in (False, True):
        sim = DeltaSim(robot.params, home=robot.params.home)
        core = ControllerCore(robot, ControllerConfig())
        run = LockstepRunner(sim, core)
        run.enable()
        run.run(50, record=False)
        if not steady:
            m, q99 = per_call_us(lambda: run.run(1, record=False), 20000)
            ref = m
            out.append(("a whole servo period holding (core.tick, drives, 2 substeps): Python path", f"{m:.2f}",
                        f"{q99:.2f}", "1.00"))
            continue
        from delta_control.closed_loop.steady_kernel import ROW_WIDTH
        S, rows = SteadyPeriods(core, sim), np.zeros((5, ROW_WIDTH))
        if not S.arm(sim.t - sim.period):
            out.append((f"the same period as one compiled call: not armed ({S.why})", "", "", ""))
            continue
        m, q99 = per_call_us(lambda: S.period(rows, 0), 20000)
        if sum(S.fallbacks):                  # (a period it left to the Python path measures nothing)
            out.append((f"the same period as one compiled call: {sum(S.fallbacks)} left to the Python path", "", "", ""))
            continue
        out.append(("the same period as one compiled call (closed_loop/steady.py)", f"{m:.2f}", f"{q99:.2f}",
                    f"{m / ref:.2f}"))
    return out


if __name__ == "__main__":
    run()
