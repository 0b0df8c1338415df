"""Deterministic closed loop in one process: the sim core and the controller core wired
directly (no ROS), one servo period per controller tick.  Used by tests and benchmarks."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.admission import TrajectoryRejected
from ..control.core import ControllerCore
from ..shared.states import FAULT, TRACKING, DriveReport, DriveState
from ..sim.servo_sim import DeltaSim


# ------------------------------------------------------------ single-threaded entry points (tests, benchmarks)
def prepare_cartesian(core: ControllerCore, t_pts, p, v=None, a=None, start: float = 0.0, label: str = "cartesian"):
    """Validate a platform trajectory (times from start, s; m, m/s, m/s^2); raises TrajectoryRejected."""
    return core.admit(core.admission.cartesian, None, t_pts, p, v, a, start, label)


def prepare_joint(core: ControllerCore, t_pts, q, qd=None, qdd=None, start: float = 0.0, label: str = "joint"):
    """Validate a joint-space trajectory (rad, rad/s, rad/s^2); raises TrajectoryRejected."""
    return core.admit(core.admission.joint, None, t_pts, q, qd, qdd, start, label)


def prepare_goal(core: ControllerCore, goal, start: float = 0.0):
    """Plan a jerk-limited move (ruckig) from the reference state at `start` to `goal` (m)."""
    return core.admit(core.admission.goal, None, goal, start)


def _submit(core, prep, now):
    try:
        ref = prep()
    except TrajectoryRejected as e:
        return False, f"rejected: {e}"
    return core.install(ref, now)


def submit_cartesian(core, t_pts, p, v=None, a=None, now: float = 0.0, label: str = "cartesian"):
    """prepare + start at `now`: (ok, message)."""
    return _submit(core, lambda: prepare_cartesian(core, t_pts, p, v, a, now, label), now)


def submit_joint(core, t_pts, q, qd=None, qdd=None, now: float = 0.0, label: str = "joint"):
    return _submit(core, lambda: prepare_joint(core, t_pts, q, qd, qdd, now, label), now)


def submit_goal(core, goal, now: float = 0.0):
    return _submit(core, lambda: prepare_goal(core, goal, now), now)


def reset(core, now: float, q, v):
    """FAULT -> HOLD (through STARTING while the drives have not confirmed), re-seeded from the
    measured state: what the node's activate does after a fault, in one call."""
    if core.state != FAULT:
        return True, f"no fault to reset (state {core.state})"
    core.clear_fault()
    return core.enable(now, q, v, after_reset=True)


def drive_report(sim: DeltaSim) -> DriveReport:
    """What the sim's drives would publish, for a controller that owns them."""
    d = sim.drives
    return DriveReport(DriveState(d.state), d.fault_reason, True, d.brake_engaged)


@dataclass
class Log:
    t: list = field(default_factory=list)
    q: list = field(default_factory=list)          # measured (encoder) rad
    q_des: list = field(default_factory=list)
    p: list = field(default_factory=list)          # true platform point (sim) m
    p_des: list = field(default_factory=list)
    tau: list = field(default_factory=list)        # commanded N m
    ff: list = field(default_factory=list)         # feedforward part N m
    state: list = field(default_factory=list)

    def arrays(self):
        return {k: np.array(v) if k != "state" else v for k, v in self.__dict__.items()}


class LockstepRunner:
    def __init__(self, sim: DeltaSim, core: ControllerCore):
        self.sim, self.core = sim, core
        self.log = Log()

    def enable(self):
        fb = self.sim.feedback()
        self.core.set_drives(drive_report(self.sim))
        ok, msg = self.core.enable(self.sim.t, fb.position, fb.velocity)
        self.run(1)                        # first hold command before the drives open their brakes
        self.sim.enable()
        return ok, msg

    def run(self, n: int, record: bool = True):
        sim, core, log = self.sim, self.core, self.log
        for _ in range(n):
            fb = sim.feedback()
            core.set_drives(drive_report(sim))
            tau = core.tick(sim.t, fb.position, fb.velocity, fb.t)
            if tau is not None:
                sim.command(tau)
            if core.wants_drives_off and sim.drives.state == "enabled":
                sim.disable()                  # what the node's drive client does
            if record:
                log.t.append(sim.t)
                log.q.append(fb.position)
                log.q_des.append(core.command.last_des[0] if core.command.last_des[0] is not None else [np.nan] * 3)
                log.p.append(sim.platform_position())
                d = core.admission.desired_cartesian(core.snapshot(), sim.t)
                log.p_des.append(d[0] if d is not None else np.full(3, np.nan))
                log.tau.append(tau if tau is not None else (np.nan,) * 3)
                log.ff.append(core.command.feedforward.ff)
                log.state.append(core.state)
            sim.step()
        return self.log

    def run_until_idle(self, max_ticks: int, record: bool = True):
        """Run until the controller leaves TRACKING (or max_ticks)."""
        for _ in range(max_ticks):
            self.run(1, record)
            if self.core.state != TRACKING:
                break
        return self.log
