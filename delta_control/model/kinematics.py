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


def rod_directions(params: DeltaParams, legs: LegState) -> np.ndarray:
    """Rows of J_x (Eq 8): unit rod vectors R u_2i in the base frame, shape (N, 3 legs, 3)."""
    c, s = _phi(params)
    psi = legs.theta1 + legs.theta2
    s3, c3 = np.sin(legs.theta3), np.cos(legs.theta3)
    ux, uy, uz = np.cos(psi) * s3, c3, np.sin(psi) * s3
    return np.stack([ux * c - uy * s, ux * s + uy * c, uz], axis=-1)


def jacobians(params: DeltaParams, legs: LegState):
    """J_x (N,3,3) and the diagonal of J_q (N,3) of Eq 8: J_x p_dot = J_q theta_dot."""
    Jx = rod_directions(params, legs)
    jq = params.l1 * np.sin(legs.theta2) * np.sin(legs.theta3)
    return Jx, jq


def jacobian(params: DeltaParams, p: np.ndarray) -> np.ndarray:
    """J = J_q^-1 J_x (N, 3, 3): theta_dot = J p_dot (Eq 8)."""
    legs = inverse_kinematics_legs(params, p)
    Jx, jq = jacobians(params, legs)
    return Jx / jq[:, :, None]


def passive_rates(params: DeltaParams, legs: LegState, theta1_dot: np.ndarray, p_dot: np.ndarray):
    """Eq 9, corrected: theta3_dot, theta2_dot (N, 3) from the LEG-frame velocity R^T p_dot."""
    c, s = _phi(params)
    l2 = params.l2
    vx, vy, vz = p_dot[:, 0:1], p_dot[:, 1:2], p_dot[:, 2:3]
    v1 = c * vx + s * vy            # ^i p_dot, leg-frame components
    v2 = -s * vx + c * vy
    v3 = np.broadcast_to(vz, v1.shape)
    t1, t2, t3 = legs.theta1, legs.theta2, legs.theta3
    s3 = np.sin(t3)
    theta3_dot = -v2 / (l2 * s3)
    theta2_dot = ((-v1 * np.cos(t1) - v3 * np.sin(t1) + l2 * np.cos(t2) * np.cos(t3) * theta3_dot)
                  / (l2 * np.sin(t2) * s3) - theta1_dot)
    return theta3_dot, theta2_dot


def joint_velocities(params: DeltaParams, p: np.ndarray, p_dot: np.ndarray, legs: LegState | None = None):
    """Eqs 8-9: (theta_dot, theta2_dot, theta3_dot), each (N, 3)."""
    legs = inverse_kinematics_legs(params, p) if legs is None else legs
    Jx, jq = jacobians(params, legs)
    theta_dot = np.einsum("nij,nj->ni", Jx, p_dot) / jq
    theta3_dot, theta2_dot = passive_rates(params, legs, theta_dot, p_dot)
    return theta_dot, theta2_dot, theta3_dot


def jacobian_rates(params: DeltaParams, legs: LegState, theta_dot, theta2_dot, theta3_dot):
    """d/dt of J_x (N,3,3) and of diag(J_q) (N,3), the terms the paper omits under Eq 11.

    Row i of J_x is R u_2i, so its rate is R u2_dot with
    u2_dot = theta3_dot [c3 c(psi), -s3, c3 s(psi)] + psi_dot s3 [-s(psi), 0, c(psi)], psi = theta1 + theta2;
    diag(J_q) = l1 s2 s3, so its rate is l1 (c2 s3 theta2_dot + s2 c3 theta3_dot).
    """
    c, s = _phi(params)
    t2, t3 = legs.theta2, legs.theta3
    psi = legs.theta1 + t2
    cp, sp, s3, c3 = np.cos(psi), np.sin(psi), np.sin(t3), np.cos(t3)
    psi_dot = theta_dot + theta2_dot
    dux = theta3_dot * c3 * cp - psi_dot * s3 * sp
    duy = -theta3_dot * s3
    duz = theta3_dot * c3 * sp + psi_dot * s3 * cp
    Jx_dot = np.stack([dux * c - duy * s, dux * s + duy * c, duz], axis=-1)
    jq_dot = params.l1 * (np.cos(t2) * s3 * theta2_dot + np.sin(t2) * c3 * theta3_dot)
    return Jx_dot, jq_dot


def joint_accelerations(params: DeltaParams, p, p_dot, p_ddot, legs: LegState | None = None):
    """Eq 11: theta_ddot = J_q^-1 (J_x_dot p_dot + J_x p_ddot - J_q_dot theta_dot), (N, 3).

    Returns (theta_ddot, theta_dot, legs).  Built from the one copy of each equation
    (``jacobians``: Eq 8, ``passive_rates``: Eq 9, ``jacobian_rates``: the rates under Eq 11).
    """
    legs = inverse_kinematics_legs(params, p) if legs is None else legs
    Jx, jq = jacobians(params, legs)
    theta_dot = np.einsum("nij,nj->ni", Jx, p_dot) / jq                          # Eq 8
    theta3_dot, theta2_dot = passive_rates(params, legs, theta_dot, p_dot)        # Eq 9
    Jx_dot, jq_dot = jacobian_rates(params, legs, theta_dot, theta2_dot, theta3_dot)
    theta_ddot = (np.einsum("nij,nj->ni", Jx_dot, p_dot) + np.einsum("nij,nj->ni", Jx, p_ddot)
                  - jq_dot * theta_dot) / jq                                      # Eq 11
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
