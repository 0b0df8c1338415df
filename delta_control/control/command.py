"""The joint torque a commanding state sends each 5 kHz tick (plain Python, no ROS): the PID on
the held point plus its gravity torque, or the PID on a reference sample plus the mode's model
term (feedforward.py), clamped to the torque limit.  ControllerCore decides which; this computes
it and keeps what was last commanded (the state topics read it)."""
from __future__ import annotations

from ..model.robot import DeltaRobot
from .controller_config import ControlMode, ControllerConfig
from .feedforward import Feedforward, holding_torque
from .pid import JointPID

ZERO = (0.0, 0.0, 0.0)


class JointCommand:
    def __init__(self, robot: DeltaRobot, cfg: ControllerConfig):
        self.fast = robot.fast
        self.pid = JointPID(cfg.gains, cfg.dt)
        self.feedforward = Feedforward(robot)
        self.hold_q = self.hold_p = None        # rad, the held position; m, its FK (None: no solution)
        self.hold_tau = self.last_tau = self.last_u = ZERO   # N m: the hold's gravity torque; the last command, its PID part
        self.last_des = (None, None)            # (rad, rad/s): the reference sample last commanded
        self.last_acc = ZERO                    # rad/s^2: its acceleration (a row of the reference: no copy)
        self.did_ff = False                     # the last tick made a 1 kHz model update

    def set_robot(self, robot: DeltaRobot, holding: bool) -> None:
        """A new model; holding: the held point's gravity torque becomes the new model's at once."""
        self.fast = robot.fast
        self.feedforward.set_robot(robot)
        if holding and self.hold_q is not None:
            self.hold_still(self.hold_q)

    def hold_still(self, q) -> None:
        """Freeze the reference at q (rad) with its gravity torque as feedforward."""
        self.hold_q = tuple(float(x) for x in q)
        self.hold_p, self.hold_tau = holding_torque(self.fast, self.hold_q)
        self.feedforward.ff = self.hold_tau
        self.last_des = (list(self.hold_q), [0.0, 0.0, 0.0])
        self.last_acc = ZERO

    def holding(self, q, v, lim: float):
        """The held point's command: PID at rest plus the gravity torque (N m, 3)."""
        u = self.pid.update(self.hold_q, ZERO, q, v)
        g = self.hold_tau
        self.last_u, self.did_ff = tuple(u), False
        self.last_tau = (max(-lim, min(lim, u[0] + g[0])), max(-lim, min(lim, u[1] + g[1])),
                         max(-lim, min(lim, u[2] + g[2])))
        return self.last_tau

    def tracking(self, c: ControllerConfig, ref, k: int, qr, vr, q, v, slot: int):
        """Reference sample k (qr, vr) of `ref`: PID plus the mode's model term (N m, 3)."""
        self.last_des, self.last_acc = (qr, vr), ref.qdd[k]
        u = self.pid.update(qr, vr, q, v)
        if c.mode == ControlMode.PID:
            tau, self.did_ff = u, False
        elif c.mode == ControlMode.PID_FF:           # 1 kHz: a new feedforward every `decimation` ticks
            ff, self.did_ff = self.feedforward.along(ref, k, c.decimation, c.ff_interpolation)
            tau = (u[0] + ff[0], u[1] + ff[1], u[2] + ff[2])
        else:
            tau, self.did_ff = self.feedforward.computed_torque(q, v, u, ref.qdd[k], slot)
        self.last_u = tuple(u)
        lim = c.torque_limit
        self.last_tau = (max(-lim, min(lim, tau[0])), max(-lim, min(lim, tau[1])), max(-lim, min(lim, tau[2])))
        return self.last_tau
