"""The model's part of the command, evaluated at dynamics_rate (1 kHz) while tracking.

  pid_ff           tau_ff(p_d, p_dot_d, p_ddot_d) along the reference: the paper's inverse dynamics
                   (Eqs 4-21, FastDelta.inverse_dynamics) for a Cartesian reference, M(q_d) q_ddot_d
                   + h(q_d, q_dot_d) for a joint one; held between updates, or interpolated towards
                   the next update's value (ff_interpolation)
  computed_torque  M(q), h(q, q_dot) on the measured state; the PID output is scaled by M0^-1
                   (M0 = M at home) so that the same gains mean the same in every mode
"""
from __future__ import annotations

import numpy as np

from ..model.kinematics import WorkspaceError


def holding_torque(fast, q):
    """(platform point m or None, N m): what holds the arm still at joints q - the paper's
    inverse dynamics at rest, or h(q, 0) where the Cartesian path has no solution (singular)."""
    zero = (0.0, 0.0, 0.0)
    try:
        p = fast.fk(*q)
        return p, fast.inverse_dynamics(p, zero, zero)[3]
    except (WorkspaceError, ValueError, ZeroDivisionError):
        _, h, _ = fast.joint_space(q, zero)
        return None, tuple(h)


class Feedforward:
    def __init__(self, robot):
        self.set_robot(robot)
        self.ff = (0.0, 0.0, 0.0)          # feedforward held / interpolated between updates
        self._next = (0.0, 0.0, 0.0)       # feedforward at reference index _next_k (look-ahead)
        self._next_k = -1
        self._k = -10 ** 9                 # reference index of the last update
        self._Mh = None                    # computed torque: (M, h) from the last update
        self._mh_slot = -1

    def set_robot(self, robot) -> None:
        self.fast = robot.fast
        M0, _ = robot.joint_space(robot.inverse_kinematics(np.array(robot.params.home)), np.zeros(3))
        self.M0_diag = tuple(float(M0[i, i]) for i in range(3))

    def restart(self) -> None:
        """A new reference: the next tick updates."""
        self._k = self._next_k = -10 ** 9

    def along(self, ref, k: int, decimation: int, interpolate: bool):
        """pid_ff at reference sample k: (tau_ff, updated now?)."""
        did = False
        if not (0 <= k - self._k < decimation):
            did = True
            if interpolate:
                # the previous update's look-ahead is exactly this update's value when the ticks
                # are regular: one inverse-dynamics call per update, not two
                contiguous = k == self._k + decimation and self._next_k == k
                self.ff = self._next if contiguous else self._at(ref, k)
                self._next_k = min(k + decimation, ref.n - 1)
                self._next = self._at(ref, self._next_k)
            else:
                self.ff = self._at(ref, k)
            self._k = k
        if not interpolate:
            return self.ff, did
        w = (k - self._k) / decimation
        f0, f1 = self.ff, self._next
        return (f0[0] + w * (f1[0] - f0[0]), f0[1] + w * (f1[1] - f0[1]), f0[2] + w * (f1[2] - f0[2])), did

    def computed_torque(self, q, v, u, qdd, slot: int):
        """tau = M(q) (q_ddot_d + M0^-1 u) + h(q, q_dot), M and h once per 1 kHz slot: (tau, updated now?)."""
        did = slot != self._mh_slot or self._Mh is None
        if did:
            self._mh_slot = slot
            M, h, _ = self.fast.joint_space(tuple(q), tuple(v))
            self._Mh = (M, h)
        M, h = self._Mh
        m0 = self.M0_diag
        acc = (qdd[0] + u[0] / m0[0], qdd[1] + u[1] / m0[1], qdd[2] + u[2] / m0[2])
        return tuple(M[r][0] * acc[0] + M[r][1] * acc[1] + M[r][2] * acc[2] + h[r] for r in range(3)), did

    def _at(self, r, k: int):
        if r.p is not None:
            return self.fast.inverse_dynamics(r.p[k].tolist(), r.pd[k].tolist(), r.pdd[k].tolist())[3]
        M, h, _ = self.fast.joint_space(tuple(r.q[k].tolist()), tuple(r.qd[k].tolist()))
        a = r.qdd[k]
        return tuple(M[i][0] * a[0] + M[i][1] * a[1] + M[i][2] * a[2] + h[i] for i in range(3))
