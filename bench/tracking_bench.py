"""Closed-loop tracking, deterministic lockstep in one process against the MuJoCo 'full'
variant (payload 0.5 kg): pid vs pid_ff vs computed_torque with the same gains."""
import numpy as np

from delta_control.closed_loop.lockstep import submit_cartesian
from delta_control.control.controller_config import ControllerConfig
from delta_control.control.core import ControllerCore
from delta_control.closed_loop.lockstep import LockstepRunner
from delta_control.model.robot import DeltaRobot
from delta_control.model.params import DeltaParams
from delta_control.sim.servo_sim import DeltaSim, DriveConfig
from delta_control.control.trajectory import paper_line, pick_and_place

from .common import table


def track(R, mode, traj):
    P = R.params
    t, p, v, a = traj.sample_uniform(1000)
    sim = DeltaSim(P, "full", DriveConfig(), home=p[0])
    core = ControllerCore(R, ControllerConfig(mode=mode))
    run = LockstepRunner(sim, core)
    run.enable()
    run.run(100)
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert ok, msg
    i0 = len(run.log.t)
    run.run_until_idle(200000)
    L = run.log.arrays()
    e = np.linalg.norm(L["p"][i0:] - L["p_des"][i0:], axis=1) * 1e3
    qe = np.abs(np.array(L["q"][i0:]) - np.array(L["q_des"][i0:])) * 1e3
    return np.sqrt(np.mean(e ** 2)), e.max(), np.sqrt(np.mean(qe ** 2, axis=0)), np.abs(L["tau"][i0:]).max()


def run():
    R = DeltaRobot()
    P = R.params
    cases = [("line x 7 m/s", paper_line("x", center=P.home)), ("line y 7 m/s", paper_line("y", center=P.home)),
             ("pick-and-place 25/305/25 x1", pick_and_place(center=(0.0, 0.0, 0.40), cycles=1))]
    rows, ratios = [], []
    for name, traj in cases:
        res = {m: track(R, m, traj) for m in ("pid", "pid_ff", "computed_torque")}
        for m, (rms, mx, qj, tmax) in res.items():
            rows.append((name, m, f"{rms:.3f}", f"{mx:.3f}", " / ".join(f"{x:.3f}" for x in qj), f"{tmax:.1f}"))
        ratios.append((name, f"{res['pid'][0] / res['pid_ff'][0]:.1f}x", f"{res['pid'][0] / res['computed_torque'][0]:.1f}x"))
    table("Tracking, lockstep in one process, MuJoCo full variant, payload 0.5 kg, gains kp 3000 / ki 60000 / kd 20",
          ["trajectory", "mode", "RMS mm", "max mm", "joint RMS mrad (1/2/3)", "peak torque N m"], rows)
    table("Error reduction by the model at equal gains", ["trajectory", "pid / pid_ff", "pid / computed_torque"], ratios)


if __name__ == "__main__":
    run()
