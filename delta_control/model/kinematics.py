"""Delta robot kinematics, vectorised over a batch of samples (Park et al. 2013, Eqs 2-11).

Frames and units (the paper's): base frame O at the centre of the fixed base, z down; leg i's
frame is the base frame rotated by phi_i about z, with its origin moved to A_i (x_i points
radially out).  Lengths in m, angles in rad, time in s.

Arrays: a point batch ``p`` has shape (N, 3) (columns x, y, z); per-leg quantities have shape
(N, 3) (column i = leg i).  Every function here takes batches; the lean single-sample path for
the 1 kHz loop lives in :mod:`delta_control.model.fastpath` and is tested against this module.

Errata applied (see docs/paper_errata.md): Eq 6's ``u_3i`` is ``u_2i``; Eq 9 needs the
leg-frame velocity ``R^T p_dot``, not the base-frame components.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:                      # annotations only: params imports this module, not the reverse
    from .params import DeltaParams


class WorkspaceError(ValueError):
    """A platform point or joint configuration the robot cannot reach (or must not use)."""


@dataclass
class LegState:
    """Inverse kinematics of a batch: every array is (N, 3), column i = leg i."""

    theta1: np.ndarray   # actuated angles (rad), Eq 5
    theta2: np.ndarray   # passive elbow angle (rad), Eq 4
    theta3: np.ndarray   # passive rod out-of-plane angle (rad), Eq 4
    b1: np.ndarray       # leg-frame components of p + b - a (m), Eq 4's b_1i, b_2i, b_3i
    b2: np.ndarray
    b3: np.ndarray
    valid: np.ndarray    # (N,) bool: every leg reachable (|b2/l2| <= 1 and |kappa| <= 1)


def _phi(params: DeltaParams):
    phi = np.asarray(params.phi, dtype=float)
    return np.cos(phi), np.sin(phi)


def leg_components(params: DeltaParams, p: np.ndarray):
    """b_1i, b_2i, b_3i of Eq 4: ^i(p + b - a) = R^T p + [b - a, 0, 0]."""
    c, s = _phi(params)
    x, y, z = p[:, 0:1], p[:, 1:2], p[:, 2:3]
    b1 = c * x + s * y + (params.b - params.a)
    b2 = -s * x + c * y
    b3 = np.broadcast_to(z, b1.shape)
    return b1, b2, b3


def inverse_kinematics_legs(params: DeltaParams, p: np.ndarray) -> LegState:
    """Eqs 4-5 for a batch of points p (N, 3).  Unreachable legs come back as NaN, valid False."""
    l1, l2 = params.l1, params.l2
    b1, b2, b3 = leg_components(params, p)
    c3 = b2 / l2
    ok3 = np.abs(c3) <= 1.0
    theta3 = np.arccos(np.clip(c3, -1.0, 1.0))
    s3 = np.sin(theta3)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (b1 * b1 + b2 * b2 + b3 * b3 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2 * s3)
    ok2 = np.abs(kappa) <= 1.0
    # theta2 = +acos(kappa) is the working assembly mode (elbow out)
    theta2 = np.arccos(np.clip(kappa, -1.0, 1.0))
    g1 = l1 + l2 * np.cos(theta2) * s3
    g2 = l2 * np.sin(theta2) * s3
    theta1 = np.arctan2(-g2 * b1 + g1 * b3, g1 * b1 + g2 * b3)
    legok = ok3 & ok2
    bad = ~legok
    for arr in (theta1, theta2, theta3):
        arr[bad] = np.nan
    return LegState(theta1, theta2, theta3, b1, b2, b3, legok.all(axis=1))


# Eqs 8-11 once each, per component in the leg frame (each (N, 3 legs)); the matrix forms
# (J_x, its rate) are these components rotated into the base frame and stacked.
def _trig(legs: LegState):
    """cos/sin of theta1, theta2, theta3 and of psi = theta1 + theta2."""
    c1, s1 = np.cos(legs.theta1), np.sin(legs.theta1)
    c2, s2 = np.cos(legs.theta2), np.sin(legs.theta2)
    c3, s3 = np.cos(legs.theta3), np.sin(legs.theta3)
    return c1, s1, c2, s2, c3, s3, c1 * c2 - s1 * s2, s1 * c2 + c1 * s2


def _leg_frame(params: DeltaParams, x: np.ndarray):
    """R_i^T x for each leg: the leg-frame components of a base-frame vector (Eq 9 erratum)."""
    c, s = _phi(params)
    vx, vy, vz = x[:, 0:1], x[:, 1:2], x[:, 2:3]
    return c * vx + s * vy, -s * vx + c * vy, np.broadcast_to(vz, (len(x), 3))


def _rates(params: DeltaParams, tr, v1, v2, v3, theta_dot=None):
    """Eq 8 (theta_dot = u2 . v / jq, unless given) and Eq 9 (theta3_dot, theta2_dot) from the
    leg-frame velocity; returns (theta_dot, theta2_dot, theta3_dot, jq)."""
    c1, s1, c2, s2, c3, s3, cp, sp = tr
    l1, l2 = params.l1, params.l2
    jq = l1 * s2 * s3                                                   # diag(J_q), Eq 8
    if theta_dot is None:
        theta_dot = (cp * s3 * v1 + c3 * v2 + sp * s3 * v3) / jq        # Eq 8
    t3d = -v2 / (l2 * s3)                                               # Eq 9
    t2d = (-v1 * c1 - v3 * s1 + l2 * c2 * c3 * t3d) / (l2 * s2 * s3) - theta_dot
    return theta_dot, t2d, t3d, jq


def _rod_rates(params: DeltaParams, tr, theta_dot, theta2_dot, theta3_dot):
    """The terms the paper omits under Eq 11, leg frame: d/dt of u2 = [c(psi) s3, c3, s(psi) s3]
    and of diag(J_q) = l1 s2 s3.  Returns (dux, duy, duz, jq_dot)."""
    c1, s1, c2, s2, c3, s3, cp, sp = tr
    psi_dot = theta_dot + theta2_dot
    dux = theta3_dot * c3 * cp - psi_dot * s3 * sp
    duy = -theta3_dot * s3
    duz = theta3_dot * c3 * sp + psi_dot * s3 * cp
    jq_dot = params.l1 * (c2 * s3 * theta2_dot + s2 * c3 * theta3_dot)
    return dux, duy, duz, jq_dot


def _to_base(params: DeltaParams, ux, uy, uz) -> np.ndarray:
    """Leg-frame components of one vector per leg -> base-frame rows (N, 3 legs, 3)."""
    c, s = _phi(params)
    return np.stack([ux * c - uy * s, ux * s + uy * c, uz], axis=-1)


def rod_directions(params: DeltaParams, legs: LegState) -> np.ndarray:
    """Rows of J_x (Eq 8): unit rod vectors R u_2i in the base frame, shape (N, 3 legs, 3)."""
    c1, s1, c2, s2, c3, s3, cp, sp = _trig(legs)
    return _to_base(params, cp * s3, c3, sp * s3)


def jacobians(params: DeltaParams, legs: LegState):
    """J_x (N,3,3) and the diagonal of J_q (N,3) of Eq 8: J_x p_dot = J_q theta_dot."""
    return rod_directions(params, legs), params.l1 * np.sin(legs.theta2) * np.sin(legs.theta3)


def jacobian(params: DeltaParams, p: np.ndarray) -> np.ndarray:
    """J = J_q^-1 J_x (N, 3, 3): theta_dot = J p_dot (Eq 8)."""
    legs = inverse_kinematics_legs(params, p)
    Jx, jq = jacobians(params, legs)
    return Jx / jq[:, :, None]


def passive_rates(params: DeltaParams, legs: LegState, theta1_dot: np.ndarray, p_dot: np.ndarray):
    """Eq 9, corrected: theta3_dot, theta2_dot (N, 3) from the LEG-frame velocity R^T p_dot."""
    _, t2d, t3d, _ = _rates(params, _trig(legs), *_leg_frame(params, p_dot), theta_dot=theta1_dot)
    return t3d, t2d


def joint_velocities(params: DeltaParams, p: np.ndarray, p_dot: np.ndarray, legs: LegState | None = None):
    """Eqs 8-9: (theta_dot, theta2_dot, theta3_dot), each (N, 3)."""
    legs = inverse_kinematics_legs(params, p) if legs is None else legs
    theta_dot, t2d, t3d, _ = _rates(params, _trig(legs), *_leg_frame(params, p_dot))
    return theta_dot, t2d, t3d


def jacobian_rates(params: DeltaParams, legs: LegState, theta_dot, theta2_dot, theta3_dot):
    """d/dt of J_x (N,3,3) and of diag(J_q) (N,3), the terms the paper omits under Eq 11."""
    dux, duy, duz, jq_dot = _rod_rates(params, _trig(legs), theta_dot, theta2_dot, theta3_dot)
    return _to_base(params, dux, duy, duz), jq_dot


def joint_accelerations(params: DeltaParams, p, p_dot, p_ddot, legs: LegState | None = None):
    """Eq 11: theta_ddot = J_q^-1 (J_x_dot p_dot + J_x p_ddot - J_q_dot theta_dot), (N, 3).

    Returns (theta_ddot, theta_dot, legs).  Evaluated per component in the leg frame with the
    same helpers as the matrix forms (no (N,3,3) temporaries: this is the batch hot path)."""
    legs = inverse_kinematics_legs(params, p) if legs is None else legs
    tr = _trig(legs)
    c3, s3, cp, sp = tr[4], tr[5], tr[6], tr[7]
    v1, v2, v3 = _leg_frame(params, p_dot)
    a1, a2, a3 = _leg_frame(params, p_ddot)
    theta_dot, t2d, t3d, jq = _rates(params, tr, v1, v2, v3)                   # Eqs 8-9
    dux, duy, duz, jqd = _rod_rates(params, tr, theta_dot, t2d, t3d)
    theta_ddot = (dux * v1 + duy * v2 + duz * v3 + cp * s3 * a1 + c3 * a2 + sp * s3 * a3
                  - jqd * theta_dot) / jq                                     # Eq 11
    return theta_ddot, theta_dot, legs


# ---------------------------------------------------------------- forward kinematics
def elbow_points(params: DeltaParams, theta: np.ndarray) -> np.ndarray:
    """Elbows M_i = A_i + l1 u_1i in the base frame, (N, 3 legs, 3)."""
    c, s = _phi(params)
    r = params.a + params.l1 * np.cos(theta)
    return np.stack([r * c, r * s, params.l1 * np.sin(theta)], axis=-1)


def forward_kinematics(params: DeltaParams, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Platform point p (N, 3) for arm angles theta (N, 3): the working (lower, z larger) mode.

    The platform point lies at distance l2 from each shifted elbow C_i = M_i - b e_i
    (three spheres).  Returns (p, valid); invalid samples are NaN.
    """
    c, s = _phi(params)
    M = elbow_points(params, theta)
    C = M - params.b * np.stack([c, s, np.zeros(3)], axis=-1)[None]
    c1, c2, c3 = C[:, 0], C[:, 1], C[:, 2]
    # local orthonormal frame from the three centres (classic trilateration)
    d21, d31 = c2 - c1, c3 - c1
    d = np.linalg.norm(d21, axis=1)
    ex = d21 / d[:, None]
    i = np.einsum("nj,nj->n", ex, d31)
    ey_ = d31 - i[:, None] * ex
    jn = np.linalg.norm(ey_, axis=1)
    ey = ey_ / jn[:, None]
    ez = np.cross(ex, ey)
    x = d / 2.0
    y = (i * i + jn * jn) / (2.0 * jn) - i * x / jn
    z2 = params.l2 ** 2 - x * x - y * y
    valid = (z2 >= 0.0) & (jn > 1e-12)
    z = np.sqrt(np.where(valid, z2, np.nan))
    base = c1 + x[:, None] * ex + y[:, None] * ey
    pa, pb = base + z[:, None] * ez, base - z[:, None] * ez
    p = np.where((pa[:, 2] >= pb[:, 2])[:, None], pa, pb)
    return p, valid


# ---------------------------------------------------------------- workspace and singularities
def singularity_measures(params: DeltaParams, legs: LegState):
    """(serial, parallel), each (N,): serial = min_i |s theta2_i s theta3_i| (0 when an arm and
    its rod align: J_q singular, the workspace boundary); parallel = |det J_x| with unit rows
    (0 when the three rods are coplanar: J_x singular, the platform gains a freedom)."""
    Jx, jq = jacobians(params, legs)
    serial = np.min(np.abs(jq), axis=1) / params.l1
    v = legs.valid
    parallel = np.abs(np.linalg.det(np.where(v[:, None, None], Jx, np.eye(3))))
    parallel[~v] = np.nan
    return serial, parallel


REASONS = ("ok", "unreachable", "joint_limit", "serial_singularity", "parallel_singularity", "not_finite")


def workspace_check(params: DeltaParams, p: np.ndarray):
    """Classify each point of (N, 3): returns (code (N,) int, legs, serial, parallel).

    code indexes :data:`REASONS`: 0 usable, else why not (first failing rule).
    """
    p = np.asarray(p, dtype=float)
    finite = np.isfinite(p).all(axis=1)
    pp = np.where(finite[:, None], p, 0.0)
    legs = inverse_kinematics_legs(params, pp)
    serial, parallel = singularity_measures(params, legs)
    t = legs.theta1
    with np.errstate(invalid="ignore"):
        inlim = ((t >= params.theta_min) & (t <= params.theta_max)).all(axis=1)
        code = np.zeros(len(p), dtype=int)
        code[~(parallel >= params.parallel_margin)] = 4
        code[~(serial >= params.serial_margin)] = 3
    code[~inlim] = 2
    code[~legs.valid] = 1
    code[~finite] = 5
    return code, legs, serial, parallel


def home_position(params: DeltaParams) -> np.ndarray:
    """A reachable point on the z axis halfway through the reachable depth (for assembly checks)."""
    zs = np.linspace(0.0, params.l1 + params.l2, 400)[1:]
    p = np.stack([np.zeros_like(zs), np.zeros_like(zs), zs], axis=1)
    legs = inverse_kinematics_legs(params, p)
    s2 = np.where(np.isnan(legs.theta2), 0.0, np.abs(np.sin(legs.theta2)))
    ok = legs.valid & (s2.min(axis=1) > 0.05)
    if not ok.any():
        raise ValueError("no point on the base's z axis is reachable by all three legs "
                         f"(a={params.a}, b={params.b}, l1={params.l1}, l2={params.l2})")
    zok = zs[ok]
    return np.array([0.0, 0.0, 0.5 * (zok.min() + zok.max())])
