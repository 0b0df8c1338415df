"""``DeltaRobot``: the public face of the model (kinematics, dynamics, workspace).

Every method takes one sample (shape (3,)) or a batch (shape (N, 3)).  A single sample goes
through the lean float path (:mod:`fastpath`) where one exists; a batch through vectorised numpy
(:mod:`kinematics`, :mod:`dynamics`).  Units: m, m/s, m/s^2, rad, rad/s, rad/s^2, N m, N.
Frames: the paper's base frame (origin at the base centre, z down, gravity +z).

Unreachable input never yields a silent NaN: a single sample raises :class:`WorkspaceError`;
a batch raises it naming the bad samples, unless ``strict=False`` (then NaN rows plus the
per-sample report of :meth:`DeltaRobot.workspace_check`).
"""
from __future__ import annotations

import math
import os

import numpy as np

from . import dynamics as dyn
from . import kinematics as kin
from .compiled import fast_model
from .fastpath import solve3
from .kinematics import REASONS, WorkspaceError
from .params import DeltaParams

__all__ = ["DeltaRobot", "WorkspaceError", "DeltaParams"]


_isfinite = math.isfinite


def _one_sample(x):
    """Three Python floats if x is one sample ((3,) array, list or tuple of numbers), else None:
    checked cheaply so that a single-sample call costs little more than the float path itself."""
    if type(x) is np.ndarray:
        if x.shape == (3,):
            return x.tolist()
        return None
    if type(x) in (list, tuple) and len(x) == 3:
        try:
            return [float(x[0]), float(x[1]), float(x[2])]
        except (TypeError, ValueError):
            return None
    return None


def _as_batch(x, name: str):
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and a.shape == (3,):
        return a[None, :], True
    if a.ndim == 2 and a.shape[1] == 3:
        return a, False
    raise ValueError(f"{name}: expected shape (3,) or (N, 3), got {a.shape}")


class DeltaRobot:
    """The Delta robot of Park et al. (2013), simplified dynamics (Eqs 4-21, errata applied)."""

    def __init__(self, params: DeltaParams | None = None):
        self.params = params if params is not None else DeltaParams.default()
        self.fast = fast_model(self.params)      # compiled where numba can (model/compiled.py)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> "DeltaRobot":
        return cls(DeltaParams.from_yaml(path))

    def with_payload(self, payload: float) -> "DeltaRobot":
        return DeltaRobot(self.params.with_payload(payload))

    # ------------------------------------------------------------ helpers
    def _report(self, p: np.ndarray, valid: np.ndarray, what: str):
        bad = np.flatnonzero(~valid)
        code, *_ = kin.workspace_check(self.params, p[bad[:5]])
        first = ", ".join(f"#{i} p={np.array2string(p[i], precision=4)} m ({REASONS[c]})" for i, c in zip(bad[:5], code))
        raise WorkspaceError(f"{what}: {len(bad)} of {len(p)} samples cannot be reached: {first}")

    # ------------------------------------------------------------ kinematics
    def inverse_kinematics(self, p, strict: bool = True):
        """Actuated angles theta (rad) of platform point(s) p (m), Eqs 4-5."""
        one = p.tolist() if type(p) is np.ndarray and p.shape == (3,) else _one_sample(p)
        if one is not None:
            if not _isfinite(one[0] * 0.0 + one[1] * 0.0 + one[2] * 0.0):
                raise WorkspaceError(f"inverse_kinematics: non-finite point {one}")
            return np.array(self.fast.ik(*one))
        pb, single = _as_batch(p, "p")
        if single:                                # (3,) of another kind (e.g. an int array)
            return self.inverse_kinematics(pb[0].tolist())
        legs = kin.inverse_kinematics_legs(self.params, pb)
        if strict and not legs.valid.all():
            self._report(pb, legs.valid, "inverse_kinematics")
        return legs.theta1

    def passive_angles(self, p):
        """(theta2, theta3) of Eq 4, each like theta."""
        pb, single = _as_batch(p, "p")
        legs = kin.inverse_kinematics_legs(self.params, pb)
        if not legs.valid.all():
            self._report(pb, legs.valid, "passive_angles")
        return (legs.theta2[0], legs.theta3[0]) if single else (legs.theta2, legs.theta3)

    def forward_kinematics(self, theta, strict: bool = True):
        """Platform point p (m) of arm angles theta (rad): the working assembly mode."""
        tb, single = _as_batch(theta, "theta")
        if single:
            return np.array(self.fast.fk(*tb[0]))
        p, valid = kin.forward_kinematics(self.params, tb)
        if strict and not valid.all():
            bad = np.flatnonzero(~valid)
            raise WorkspaceError(f"forward_kinematics: {len(bad)} of {len(tb)} samples do not close, first #{bad[0]}")
        return p

    def jacobian(self, p):
        """J (3, 3) or (N, 3, 3) with theta_dot = J p_dot (Eq 8)."""
        pb, single = _as_batch(p, "p")
        legs = kin.inverse_kinematics_legs(self.params, pb)
        if not legs.valid.all():
            self._report(pb, legs.valid, "jacobian")
        Jx, jq = kin.jacobians(self.params, legs)
        J = Jx / jq[:, :, None]
        return J[0] if single else J

    def joint_velocities(self, p, p_dot, passive: bool = False):
        """theta_dot (rad/s), Eq 8; with passive=True also (theta2_dot, theta3_dot), Eq 9."""
        pb, single = _as_batch(p, "p")
        vb, _ = _as_batch(p_dot, "p_dot")
        legs = kin.inverse_kinematics_legs(self.params, pb)
        if not legs.valid.all():
            self._report(pb, legs.valid, "joint_velocities")
        td, t2d, t3d = kin.joint_velocities(self.params, pb, vb, legs)
        out = (td, t2d, t3d) if passive else (td,)
        out = tuple(o[0] for o in out) if single else out
        return out if passive else out[0]

    def joint_accelerations(self, p, p_dot, p_ddot):
        """theta_ddot (rad/s^2), Eq 11."""
        pb, single = _as_batch(p, "p")
        vb, _ = _as_batch(p_dot, "p_dot")
        ab, _ = _as_batch(p_ddot, "p_ddot")
        legs = kin.inverse_kinematics_legs(self.params, pb)
        if not legs.valid.all():
            self._report(pb, legs.valid, "joint_accelerations")
        tdd, _, _ = kin.joint_accelerations(self.params, pb, vb, ab, legs)
        return tdd[0] if single else tdd

    # ------------------------------------------------------------ dynamics
    def inverse_dynamics(self, p, p_dot, p_ddot, f_ext=None, full: bool = False, strict: bool = True):
        """Actuator torques tau (N m) for a platform motion, Eqs 20-21.

        f_ext: force applied to the platform by the environment (N, base frame).
        full=True returns the :class:`dynamics.InverseDynamicsResult` (lambdas, theta, rates).
        """
        if not full:
            nd = np.ndarray
            if type(p) is nd and type(p_dot) is nd and type(p_ddot) is nd and \
                    p.shape == p_dot.shape == p_ddot.shape == (3,):          # the common case, checked first
                x, v, a = p.tolist(), p_dot.tolist(), p_ddot.tolist()
            else:
                x, v, a = _one_sample(p), _one_sample(p_dot), _one_sample(p_ddot)
            if x is not None and v is not None and a is not None:   # one sample: the float path
                f = None if f_ext is None else tuple(float(c) for c in np.asarray(f_ext).ravel())
                try:
                    t = self.fast.inverse_dynamics(x, v, a, f)[3]
                except WorkspaceError:
                    if not _isfinite(x[0] * 0.0 + x[1] * 0.0 + x[2] * 0.0):
                        raise WorkspaceError("inverse_dynamics: non-finite input") from None
                    raise
                # every input reaches every torque (a NaN or inf anywhere makes one non-finite), and
                # c * 0.0 is 0.0 for every finite c and NaN otherwise: one check for the three
                if not _isfinite(t[0] * 0.0 + t[1] * 0.0 + t[2] * 0.0):
                    raise WorkspaceError("inverse_dynamics: non-finite input")
                return np.array(t)
        pb, single = _as_batch(p, "p")
        vb, _ = _as_batch(p_dot, "p_dot")
        ab, _ = _as_batch(p_ddot, "p_ddot")
        if single and not full:                   # (3,) of another kind (e.g. an int array)
            return self.inverse_dynamics(pb[0].tolist(), vb[0].tolist(), ab[0].tolist(), f_ext)
        if not (len(pb) == len(vb) == len(ab)):
            raise ValueError(f"inverse_dynamics: p, p_dot, p_ddot lengths differ ({len(pb)}, {len(vb)}, {len(ab)})")
        res = dyn.inverse_dynamics(self.params, pb, vb, ab, f_ext)
        if strict and not res.valid.all():
            self._report(pb, res.valid, "inverse_dynamics")
        if single:
            return dyn.InverseDynamicsResult(*(x[0] for x in (res.tau, res.lam, res.theta, res.theta_dot,
                                                              res.theta_ddot)), res.valid[0])
        return res if full else res.tau

    def joint_space(self, theta, theta_dot):
        """(M, h) with M(theta) theta_ddot + h(theta, theta_dot) = tau."""
        tb, single = _as_batch(theta, "theta")
        db, _ = _as_batch(theta_dot, "theta_dot")
        if single:
            M, h, _ = self.fast.joint_space(tuple(tb[0]), tuple(db[0]))
            return np.array(M), np.array(h)
        js = dyn.joint_space_terms(self.params, tb, db)
        if not js.valid.all():
            raise WorkspaceError(f"joint_space: {np.count_nonzero(~js.valid)} samples do not close")
        return js.M, js.h

    def mass_matrix(self, theta):
        return self.joint_space(theta, np.zeros_like(np.asarray(theta, dtype=float)))[0]

    def forward_dynamics(self, theta, theta_dot, tau):
        """theta_ddot = M^-1 (tau - h) (rad/s^2)."""
        tb, single = _as_batch(theta, "theta")
        if single:
            M, h, _ = self.fast.joint_space(tuple(tb[0]), tuple(np.asarray(theta_dot, float)))
            t = np.asarray(tau, float)
            return np.array(solve3(M, (t[0] - h[0], t[1] - h[1], t[2] - h[2])))
        return dyn.forward_dynamics(self.params, tb, _as_batch(theta_dot, "theta_dot")[0],
                                    _as_batch(tau, "tau")[0])

    # ------------------------------------------------------------ workspace
    def workspace_check(self, p):
        """Per-sample (codes, reasons): code 0 = usable; see :data:`kinematics.REASONS`."""
        pb, single = _as_batch(p, "p")
        code, *_ = kin.workspace_check(self.params, pb)
        reasons = [REASONS[c] for c in code]
        return (int(code[0]), reasons[0]) if single else (code, reasons)

    def in_workspace(self, p):
        """True where p is reachable, inside the joint limits and outside the singularity margins."""
        pb, single = _as_batch(p, "p")
        code, *_ = kin.workspace_check(self.params, pb)
        ok = code == 0
        return bool(ok[0]) if single else ok

    def singularity(self, p):
        """(serial, parallel) measures, see :func:`kinematics.singularity_measures`."""
        pb, single = _as_batch(p, "p")
        legs = kin.inverse_kinematics_legs(self.params, pb)
        s, q = kin.singularity_measures(self.params, legs)
        return (float(s[0]), float(q[0])) if single else (s, q)

    def home(self) -> np.ndarray:
        """A central, reachable home point (m) on the base axis."""
        return kin.home_position(self.params)
