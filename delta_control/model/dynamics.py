"""Simplified Delta inverse dynamics (Park et al. 2013, Eqs 12-21), vectorised over batches.

Model (the paper's simplification): each rod of a parallelogram carries half its mass, m2, at
each end - one point mass at the elbow M_i (moving with the arm), one at B_i (moving with the
platform); rod rotational inertia is neglected.  Generalised coordinates q = [p, theta] with the
three loop constraints Gamma_i = |M_i B_i|^2 - l2^2 = 0 (Eq 16) and Lagrange multipliers lambda_i.

Units: p in m, theta in rad, tau in N m, f_ext in N (a force applied TO the platform by the
environment, base frame); gravity is +z.

Errata applied (docs/paper_errata.md): Eq 18's U_2i uses l1 (the elbow), not l1c; Eq 19's arm
inertia is gamma^2 I_m + I_1 + m2 l1^2 (as in Eq 21), not m1 l1^2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kinematics as kin
from .params import DeltaParams


@dataclass
class InverseDynamicsResult:
    """Batch result; every array is (N, 3)."""

    tau: np.ndarray         # N m, actuator torques (Eq 21)
    lam: np.ndarray         # N/m, Lagrange multipliers (Eq 20); 2 lambda_i |MB| = rod force, N
    theta: np.ndarray       # rad
    theta_dot: np.ndarray   # rad/s
    theta_ddot: np.ndarray  # rad/s^2
    valid: np.ndarray       # (N,) bool


CHUNK = 4096   # samples per block: keeps the (N, 3) temporaries in cache for large batches


def inverse_dynamics(params: DeltaParams, p, p_dot, p_ddot, f_ext=None) -> InverseDynamicsResult:
    """The paper's procedure (end of section III): IK (4-5), rates (8-9), accelerations (11),
    multipliers (20), torques (21).  Inputs (N, 3); f_ext (N, 3) or (3,) or None."""
    p, p_dot, p_ddot = (np.asarray(x, dtype=float) for x in (p, p_dot, p_ddot))
    n = len(p)
    if n > CHUNK:
        f = None if f_ext is None else np.broadcast_to(np.asarray(f_ext, dtype=float), p.shape)
        parts = [_inverse_dynamics(params, p[i:i + CHUNK], p_dot[i:i + CHUNK], p_ddot[i:i + CHUNK],
                                   None if f is None else f[i:i + CHUNK]) for i in range(0, n, CHUNK)]
        return InverseDynamicsResult(*(np.concatenate([getattr(r, k) for r in parts])
                                       for k in ("tau", "lam", "theta", "theta_dot", "theta_ddot", "valid")))
    return _inverse_dynamics(params, p, p_dot, p_ddot, f_ext)


def _inverse_dynamics(params: DeltaParams, p, p_dot, p_ddot, f_ext=None) -> InverseDynamicsResult:
    theta_ddot, theta_dot, legs = kin.joint_accelerations(params, p, p_dot, p_ddot)
    theta = legs.theta1
    mp = params.mp_total
    g = params.gravity
    # Eq 20: 2 sum_i lambda_i d_i = mp (p_ddot - g e_z) - f_ext
    w = mp * p_ddot
    w[:, 2] -= mp * g
    if f_ext is not None:
        w = w - np.broadcast_to(np.asarray(f_ext, dtype=float), w.shape)
    # d_i = B_i - M_i (columns of Eq 20's matrix), per component (N, 3 legs)
    c, s = np.cos(np.asarray(params.phi)), np.sin(np.asarray(params.phi))
    st, ct = np.sin(theta), np.cos(theta)
    r = params.b - params.a - params.l1 * ct
    dx, dy, dz = p[:, 0:1] + r * c, p[:, 1:2] + r * s, p[:, 2:3] - params.l1 * st
    # Cramer's rule for [d1 d2 d3] x = w, with x = 2 lambda
    def cross(i, j):
        return (dy[:, i] * dz[:, j] - dz[:, i] * dy[:, j], dz[:, i] * dx[:, j] - dx[:, i] * dz[:, j],
                dx[:, i] * dy[:, j] - dy[:, i] * dx[:, j])
    c23, c31, c12 = cross(1, 2), cross(2, 0), cross(0, 1)
    det = dx[:, 0] * c23[0] + dy[:, 0] * c23[1] + dz[:, 0] * c23[2]
    valid = legs.valid & (np.abs(det) > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        half_inv = 0.5 / det
        lam = np.stack([(w[:, 0] * cc[0] + w[:, 1] * cc[1] + w[:, 2] * cc[2]) * half_inv
                        for cc in (c23, c31, c12)], axis=1)
    lam[~valid] = np.nan
    # Eq 21: tau_i = Ia th_dd - (m1 l1c + m2 l1) g c th - 2 l1 lam_i [(p.e_i + b - a) s th - p3 c th]
    bracket = legs.b1 * st - legs.b3 * ct
    tau = params.arm_inertia * theta_ddot - params.arm_gravity * ct - 2.0 * params.l1 * lam * bracket
    return InverseDynamicsResult(tau, lam, theta, theta_dot, theta_ddot, valid)


# ---------------------------------------------------------------- joint-space form
@dataclass
class JointSpaceTerms:
    """M(theta) theta_ddot + h(theta, theta_dot) = tau + K^T f_ext, batch (N, ...)."""

    M: np.ndarray          # (N, 3, 3) kg m^2
    h: np.ndarray          # (N, 3) N m: velocity-product and gravity terms
    p: np.ndarray          # (N, 3) platform point from FK
    p_dot: np.ndarray      # (N, 3) platform velocity K theta_dot
    K: np.ndarray          # (N, 3, 3) p_dot = K theta_dot, K = J^-1 = J_x^-1 J_q
    valid: np.ndarray      # (N,)


def joint_space_terms(params: DeltaParams, theta, theta_dot) -> JointSpaceTerms:
    """Mass matrix and bias of the simplified model in the actuated coordinates.

    Eliminating p with p_dot = K theta_dot and p_ddot = K theta_ddot + a0 (a0: the platform
    acceleration when theta_ddot = 0, from Eq 11) in tau = Ia th_dd - G c th + K^T mp (p_ddot - g e_z):
        M = Ia I + mp K^T K,     h = mp K^T (a0 - g e_z) - G cos theta.
    """
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    p, valid = kin.forward_kinematics(params, theta)
    pp = np.where(valid[:, None], p, 0.0)
    legs = kin.inverse_kinematics_legs(params, pp)
    # use the measured theta (not the IK re-solve) so M, h belong to the given configuration
    legs.theta1 = theta.copy()
    Jx, jq = kin.jacobians(params, legs)
    Jx_safe = np.where(valid[:, None, None], Jx, np.eye(3))
    K = np.linalg.solve(Jx_safe, np.eye(3)[None] * jq[:, None, :])      # J_x^-1 J_q
    p_dot = np.einsum("nij,nj->ni", K, theta_dot)
    t3d, t2d = kin.passive_rates(params, legs, theta_dot, p_dot)
    Jx_dot, jq_dot = kin.jacobian_rates(params, legs, theta_dot, t2d, t3d)
    # Eq 11 with theta_ddot = 0: J_x a0 = J_q_dot theta_dot - J_x_dot p_dot
    rhs = jq_dot * theta_dot - np.einsum("nij,nj->ni", Jx_dot, p_dot)
    a0 = np.linalg.solve(Jx_safe, rhs[:, :, None])[:, :, 0]
    mp = params.mp_total
    Kt = np.swapaxes(K, 1, 2)
    M = params.arm_inertia * np.eye(3)[None] + mp * Kt @ K
    grav = np.array([0.0, 0.0, params.gravity])
    h = mp * np.einsum("nij,nj->ni", Kt, a0 - grav) - params.arm_gravity * np.cos(theta)
    for arr in (M, h, p, p_dot, K):
        arr[~valid] = np.nan
    return JointSpaceTerms(M, h, p, p_dot, K, valid)


def forward_dynamics(params: DeltaParams, theta, theta_dot, tau, f_ext=None) -> np.ndarray:
    """theta_ddot = M^-1 (tau + K^T f_ext - h), batch (N, 3)."""
    js = joint_space_terms(params, theta, theta_dot)
    rhs = np.asarray(tau, dtype=float) - js.h
    if f_ext is not None:
        rhs = rhs + np.einsum("nji,nj->ni", js.K, np.broadcast_to(np.asarray(f_ext, float), rhs.shape))
    M = np.where(js.valid[:, None, None], js.M, np.eye(3))
    out = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
    out[~js.valid] = np.nan
    return out
