"""MuJoCo servo: physics step time and real-time factor at the 0.2 ms servo period, closure error
on the 7 m/s line, and lockstep cycles per second in one process."""
import time

import mujoco
import numpy as np

from delta_control.closed_loop.lockstep import submit_cartesian
from delta_control.control.controller_config import ControllerConfig
from delta_control.control.core import ControllerCore
from delta_control.closed_loop.lockstep import LockstepRunner
from delta_control.model.robot import DeltaRobot
from delta_control.model.params import DeltaParams
from delta_control.sim.servo_sim import DeltaSim, DriveConfig
from delta_control.control.trajectory import paper_line

from .common import machine, per_call_us, table


def run():
    P = DeltaParams.default()
    R = DeltaRobot(P)
    rows = []
    for variant in ("simplified", "full"):
        sim = DeltaSim(P, variant, DriveConfig(command_timeout=1e9))
        sim.enable()
        g = list(R.inverse_dynamics(np.array(P.home), np.zeros(3), np.zeros(3)))
        m, d = sim.model, sim.data
        raw, raw99 = per_call_us(lambda: mujoco.mj_step(m, d), 20000)
        step, step99 = per_call_us(lambda: (sim.command(g), sim.step()), 10000)
        rows.append((variant, m.nv, f"{raw:.1f}", f"{step:.1f} / {step99:.1f}", f"{200.0 / step:.1f}"))
    table(f"Physics per 0.2 ms servo period ({machine()})",
          ["variant", "nv", "mj_step us (one 0.1 ms substep)", "servo period us p50 / p99 (2 substeps + drives + encoder)",
           "real-time factor"], rows)
    # loop closure on the 7 m/s line, closed loop, full variant
    rows = []
    for axis in ("x", "y"):
        tr = paper_line(axis, center=P.home)
        t, p, v, a = tr.sample_uniform(1000)
        sim = DeltaSim(P, "full", DriveConfig(), home=p[0])
        core = ControllerCore(R, ControllerConfig())
        run_ = LockstepRunner(sim, core)
        run_.enable()
        run_.run(50)
        submit_cartesian(core, t, p, v, a, now=sim.t)
        worst = 0.0
        t0 = time.perf_counter()
        n = 0
        while core.state == "TRACKING":
            run_.run(1, record=False)
            worst = max(worst, sim.closure_error())
            n += 1
        el = time.perf_counter() - t0
        rows.append((axis, f"{1e3 * worst:.4f}", "0 (orientation is not a coordinate: three slides)", f"{n / el:.0f}",
                     f"{n / el * 2e-4:.1f}x"))
    table("Full variant on the 7 m/s lines, closed loop (pid_ff): constraint error and in-process lockstep speed",
          ["line", "max loop-closure error mm (limit 0.05)", "platform tilt deg (limit 0.05)", "lockstep cycles/s",
           "sim-time factor"], rows)


if __name__ == "__main__":
    run()
