"""Lean single-sample model for the real-time loop: plain floats and ``math``, no numpy.

The same equations as :mod:`kinematics` and :mod:`dynamics` (Park et al. 2013, Eqs 4-5, 8-9,
11, 20-21, errata applied), written for one sample so that a call costs microseconds, not the
~1 us per numpy call a batch path pays.  ``test/test_model.py::test_single_sample_path_equals_batch`` checks every output against the batch code.
Units: m, rad, s, N m.
"""
from __future__ import annotations

import math

from .kinematics import WorkspaceError
from .params import DeltaParams

_acos, _atan2, _sin, _cos, _sqrt = math.acos, math.atan2, math.sin, math.cos, math.sqrt


class FastDelta:
    """Single-sample Delta model.  Construct once per parameter set (payload changes: rebuild)."""

    __slots__ = ("P", "legs", "l1", "l2", "bma", "mp", "Ia", "G", "g", "l1sq_l2sq", "two_l1l2", "_ik_leg", "_leg")

    def __init__(self, params: DeltaParams):
        self.P = params
        self.legs = tuple((math.cos(f), math.sin(f)) for f in params.phi)
        self.l1, self.l2 = params.l1, params.l2
        self.bma = params.b - params.a
        self.mp, self.Ia, self.G, self.g = params.mp_total, params.arm_inertia, params.arm_gravity, params.gravity
        self.l1sq_l2sq = params.l1 ** 2 + params.l2 ** 2
        self.two_l1l2 = 2.0 * params.l1 * params.l2
        self._ik_leg = self._make_ik_leg()
        self._leg = self._make_leg()

    # ------------------------------------------------------------ IK (Eqs 4-5)
    def ik(self, x: float, y: float, z: float):
        """Arm angles (t1, t2, t3) in rad for platform point (x, y, z) m; raises WorkspaceError."""
        ik_leg, legs = self._ik_leg, self.legs
        return (ik_leg(legs[0], x, y, z, 1)[0], ik_leg(legs[1], x, y, z, 2)[0], ik_leg(legs[2], x, y, z, 3)[0])

    # ------------------------------------------------------------ full pipeline
    def inverse_dynamics(self, p, v, a, f=None):
        """The paper's procedure for one sample.

        p, v, a: platform position (m), velocity (m/s), acceleration (m/s^2), 3-sequences;
        f: external force on the platform (N) or None.
        Returns (theta, theta_dot, theta_ddot, tau), each a 3-tuple of floats.
        """
        x, y, z = p
        vx, vy, vz = v
        ax, ay, az = a
        leg = self._leg
        t1, c1, s1, t1d, t1dd, d1x, d1y, d1z, br1 = leg(self.legs[0], x, y, z, vx, vy, vz, ax, ay, az, 1)
        t2, c2, s2, t2d, t2dd, d2x, d2y, d2z, br2 = leg(self.legs[1], x, y, z, vx, vy, vz, ax, ay, az, 2)
        t3, c3, s3, t3d, t3dd, d3x, d3y, d3z, br3 = leg(self.legs[2], x, y, z, vx, vy, vz, ax, ay, az, 3)
        # --- Eq 20: solve [d1 d2 d3] (2 lambda) = mp (a - g e_z) - f by Cramer's rule
        mp = self.mp
        wx, wy, wz = mp * ax, mp * ay, mp * (az - self.g)
        if f is not None:
            wx, wy, wz = wx - f[0], wy - f[1], wz - f[2]
        # columns are d_i; det of [d1 d2 d3] = d1 . (d2 x d3)
        cx, cy, cz = d2y * d3z - d2z * d3y, d2z * d3x - d2x * d3z, d2x * d3y - d2y * d3x
        det = d1x * cx + d1y * cy + d1z * cz
        if abs(det) < 1e-12:
            raise WorkspaceError(f"point ({x:.4f}, {y:.4f}, {z:.4f}) m is a parallel singularity")
        k = -self.l1 / det                     # -2 l1 * (1/2) / det: Eq 21's factor with Cramer's 1/det
        lam1 = wx * cx + wy * cy + wz * cz
        lam2 = wx * (d3y * d1z - d3z * d1y) + wy * (d3z * d1x - d3x * d1z) + wz * (d3x * d1y - d3y * d1x)
        lam3 = wx * (d1y * d2z - d1z * d2y) + wy * (d1z * d2x - d1x * d2z) + wz * (d1x * d2y - d1y * d2x)
        # --- Eq 21: tau_i = Ia th_dd - (m1 l1c + m2 l1) g c th - 2 l1 lambda_i [b1 s th - p3 c th]
        Ia, G = self.Ia, self.G
        return ((t1, t2, t3), (t1d, t2d, t3d), (t1dd, t2dd, t3dd),
                (Ia * t1dd - G * c1 + k * lam1 * br1,
                 Ia * t2dd - G * c2 + k * lam2 * br2,
                 Ia * t3dd - G * c3 + k * lam3 * br3))

    def _make_ik_leg(self):
        """Eqs 4-5 for one leg, the one copy both :meth:`ik` and the pipeline use.  Returns theta1
        and the intermediates the rates need.  |cos theta3| = 1 (the rod along the joint axis) is
        unreachable; cos theta2 = +-1 (arm and rod aligned) is a valid IK solution."""
        l1, l2, bma, l1sq_l2sq, two_l1l2 = self.l1, self.l2, self.bma, self.l1sq_l2sq, self.two_l1l2
        inv_l2 = 1.0 / l2

        def ik_leg(cs, x, y, z, n):
            c, s = cs
            b1 = c * x + s * y + bma                                # Eq 4 (leg frame)
            b2 = -s * x + c * y
            c3 = b2 * inv_l2
            if not -1.0 < c3 < 1.0:
                raise WorkspaceError(f"point ({x:.4f}, {y:.4f}, {z:.4f}) m unreachable by leg {n}")
            s3 = _sqrt(1.0 - c3 * c3)
            c2 = (b1 * b1 + b2 * b2 + z * z - l1sq_l2sq) / (two_l1l2 * s3)
            if not -1.0 <= c2 <= 1.0:
                raise WorkspaceError(f"point ({x:.4f}, {y:.4f}, {z:.4f}) m unreachable by leg {n}")
            s2 = _sqrt(1.0 - c2 * c2)
            l2s3 = l2 * s3
            g1 = l1 + l2s3 * c2
            g2 = l2s3 * s2
            sn, cn = -g2 * b1 + g1 * z, g1 * b1 + g2 * z          # Eq 5's atan2 arguments
            return _atan2(sn, cn), b1, c3, s3, c2, s2, l2s3, g2, sn, cn
        return ik_leg

    def _make_leg(self):
        """Build the per-leg step as a closure: constants are fast locals, one reciprocal each."""
        l1, l2 = self.l1, self.l2
        ik_leg = self._ik_leg

        def leg(cs, x, y, z, vx, vy, vz, ax, ay, az, n):
            """One leg of the pipeline: IK (Eqs 4-5), rates (8-9), acceleration (11), and the
            constraint vector d_i = B_i - M_i and Eq 21's bracket.  cos/sin of the angles come
            straight from their definitions (one atan2 for theta1 itself, no other trig)."""
            c, s = cs
            t1, b1, c3, s3, c2, s2, l2s3, g2, sn, cn = ik_leg(cs, x, y, z, n)
            if s2 == 0.0:
                raise WorkspaceError(f"point ({x:.4f}, {y:.4f}, {z:.4f}) m: leg {n} stretched (serial "
                                     "singularity): its joint rate is undefined (Eq 8)")
            r = 1.0 / _sqrt(sn * sn + cn * cn)
            c1, s1 = cn * r, sn * r
            cp, sp = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2          # psi = theta1 + theta2
            ux, uz = cp * s3, sp * s3                               # rod direction u2 = [ux, c3, uz]
            inv_jq = 1.0 / (l1 * s2 * s3)                           # diag(J_q)^-1, Eq 8
            v1, v2 = c * vx + s * vy, -s * vx + c * vy              # R^T p_dot (Eq 9 erratum)
            t1d = (ux * v1 + c3 * v2 + uz * vz) * inv_jq            # Eq 8
            t3d = -v2 / l2s3                                        # Eq 9
            t2d = (-v1 * c1 - vz * s1 + l2 * c2 * c3 * t3d) / g2 - t1d
            psid = t1d + t2d
            # Eq 11: (u2_dot . v_leg + u2 . a_leg - jq_dot theta_dot) / jq
            c3t3d, s3psid = c3 * t3d, s3 * psid
            dux = c3t3d * cp - s3psid * sp
            duz = c3t3d * sp + s3psid * cp
            jqd = l1 * (c2 * s3 * t2d + s2 * c3t3d)
            a1, a2 = c * ax + s * ay, -s * ax + c * ay
            t1dd = (dux * v1 - t3d * s3 * v2 + duz * vz + ux * a1 + c3 * a2 + uz * az - jqd * t1d) * inv_jq
            return t1, c1, s1, t1d, t1dd, l2 * (ux * c - c3 * s), l2 * (ux * s + c3 * c), l2 * uz, b1 * s1 - z * c1
        return leg

    # ------------------------------------------------------------ FK
    def fk(self, t1: float, t2: float, t3: float):
        """Platform point (x, y, z) m for arm angles (rad); the working (lower) assembly mode."""
        l1, a, b, l2 = self.l1, self.P.a, self.P.b, self.l2
        C = []
        for (c, s), t in zip(self.legs, (t1, t2, t3)):
            r = a + l1 * _cos(t) - b
            C.append((r * c, r * s, l1 * _sin(t)))
        (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = C
        ex = (x2 - x1, y2 - y1, z2 - z1)
        d = _sqrt(ex[0] ** 2 + ex[1] ** 2 + ex[2] ** 2)
        ex = (ex[0] / d, ex[1] / d, ex[2] / d)
        q = (x3 - x1, y3 - y1, z3 - z1)
        i = ex[0] * q[0] + ex[1] * q[1] + ex[2] * q[2]
        ey = (q[0] - i * ex[0], q[1] - i * ex[1], q[2] - i * ex[2])
        j = _sqrt(ey[0] ** 2 + ey[1] ** 2 + ey[2] ** 2)
        if j < 1e-12:
            raise WorkspaceError("forward kinematics: elbow centres are collinear")
        ey = (ey[0] / j, ey[1] / j, ey[2] / j)
        ez = (ex[1] * ey[2] - ex[2] * ey[1], ex[2] * ey[0] - ex[0] * ey[2], ex[0] * ey[1] - ex[1] * ey[0])
        xx = d / 2.0
        yy = (i * i + j * j) / (2.0 * j) - i * xx / j
        z2_ = l2 * l2 - xx * xx - yy * yy
        if z2_ < 0.0:
            raise WorkspaceError(f"forward kinematics: arm angles ({t1:.4f}, {t2:.4f}, {t3:.4f}) rad cannot close the loops")
        zz = _sqrt(z2_)
        if ez[2] < 0.0:              # pick the solution with the larger base-frame z (platform below)
            zz = -zz
        return (x1 + xx * ex[0] + yy * ey[0] + zz * ez[0],
                y1 + xx * ex[1] + yy * ey[1] + zz * ez[1],
                z1 + xx * ex[2] + yy * ey[2] + zz * ez[2])

    # ------------------------------------------------------------ joint-space form
    def _measured_legs(self, theta, theta_dot):
        """FK of the measured arm angles and each leg's state there: (p, K = J_x^-1 J_q (3x3),
        Kinv = J_x^-1, the platform velocity K theta_dot, and per leg the trig terms plus
        Eq 9's rates (theta2_dot, theta3_dot) and the leg-frame velocity (v1, v2))."""
        p = self.fk(*theta)
        l1, l2, bma = self.l1, self.l2, self.bma
        x, y, z = p
        rows, jqs, data = [], [], []
        for (c, s), t1 in zip(self.legs, theta):
            b1 = c * x + s * y + bma
            b2 = -s * x + c * y
            c3 = b2 / l2
            s3 = _sqrt(max(0.0, 1.0 - c3 * c3))
            c1, s1 = _cos(t1), _sin(t1)
            # rod direction from the measured theta: u2 = (b - l1 u1) / l2 in the leg frame
            ux, uz = (b1 - l1 * c1) / l2, (z - l1 * s1) / l2
            cp, sp = ux / s3, uz / s3
            c2, s2 = cp * c1 + sp * s1, sp * c1 - cp * s1            # t2 = psi - t1
            rows.append((ux * c - c3 * s, ux * s + c3 * c, uz))
            jqs.append(l1 * s2 * s3)
            data.append((c, s, c1, s1, c2, s2, c3, s3, cp, sp, ux, uz))
        Kinv = _inv3(rows)                                          # J_x^-1
        K = tuple(tuple(Kinv[r][k] * jqs[k] for k in range(3)) for r in range(3))
        td = theta_dot
        vx = K[0][0] * td[0] + K[0][1] * td[1] + K[0][2] * td[2]
        vy = K[1][0] * td[0] + K[1][1] * td[1] + K[1][2] * td[2]
        vz = K[2][0] * td[0] + K[2][1] * td[1] + K[2][2] * td[2]
        legs = []
        for i, d in enumerate(data):
            c, s, c1, s1, c2, s2, c3, s3 = d[:8]
            v1, v2 = c * vx + s * vy, -s * vx + c * vy
            t3d = -v2 / (l2 * s3)                                                  # Eq 9
            t2d = (-v1 * c1 - vz * s1 + l2 * c2 * c3 * t3d) / (l2 * s2 * s3) - td[i]
            legs.append((d, v1, v2, t2d, t3d))
        return p, K, Kinv, (vx, vy, vz), legs

    def passive(self, theta, theta_dot):
        """The passive angles of the measured arm angles and their rates: (theta2, theta3,
        theta2_dot, theta3_dot), each a 3-tuple (rad, rad/s; Eqs 4 and 9)."""
        _, _, _, _, legs = self._measured_legs(theta, theta_dot)
        t2 = tuple(_atan2(d[5], d[4]) for d, *_ in legs)
        t3 = tuple(_atan2(d[7], d[6]) for d, *_ in legs)
        return t2, t3, tuple(x[3] for x in legs), tuple(x[4] for x in legs)

    # ------------------------------------------------------------ joint-space form
    def joint_space(self, theta, theta_dot):
        """(M, h, p): M as a 3x3 tuple of tuples (kg m^2), h (N m), p = FK(theta) (m), so that
        M theta_ddot + h = tau (the model of :func:`dynamics.joint_space_terms`)."""
        # tau = Ia th_dd - G c th + K^T mp (p_dd - g e_z) with p_dd = K th_dd + a0.  Columns of K
        # (K = J_x^-1 J_q) follow from the pipeline with unit joint accelerations; cheaper here:
        # build J_x, J_q, passive rates directly.
        p, K, Kinv, (vx, vy, vz), legs = self._measured_legs(theta, theta_dot)
        l1, td = self.l1, theta_dot
        rhs = []
        for i, ((c, s, c1, s1, c2, s2, c3, s3, cp, sp, ux, uz), v1, v2, t2d, t3d) in enumerate(legs):
            psid = td[i] + t2d
            dux = t3d * c3 * cp - psid * s3 * sp
            duy = -t3d * s3
            duz = t3d * c3 * sp + psid * s3 * cp
            jqd = l1 * (c2 * s3 * t2d + s2 * c3 * t3d)
            rhs.append(jqd * td[i] - (dux * v1 + duy * v2 + duz * vz))
        a0 = [Kinv[r][0] * rhs[0] + Kinv[r][1] * rhs[1] + Kinv[r][2] * rhs[2] for r in range(3)]
        a0[2] -= self.g
        mp, Ia, G = self.mp, self.Ia, self.G
        M = tuple(tuple((Ia if r == k else 0.0) + mp * (K[0][r] * K[0][k] + K[1][r] * K[1][k] + K[2][r] * K[2][k])
                        for k in range(3)) for r in range(3))
        h = tuple(mp * (K[0][r] * a0[0] + K[1][r] * a0[1] + K[2][r] * a0[2]) - G * _cos(theta[r]) for r in range(3))
        return M, h, p


def _inv3(m):
    (a, b, c), (d, e, f), (g, h, i) = m
    A, B, C = e * i - f * h, -(d * i - f * g), d * h - e * g
    det = a * A + b * B + c * C
    if abs(det) < 1e-12:
        raise WorkspaceError("parallel singularity: J_x is singular")
    r = 1.0 / det
    return ((A * r, -(b * i - c * h) * r, (b * f - c * e) * r),
            (B * r, (a * i - c * g) * r, -(a * f - c * d) * r),
            (C * r, -(a * h - b * g) * r, (a * e - b * d) * r))


def solve3(M, b):
    """x = M^-1 b for a 3x3 tuple matrix (Cramer); used for forward dynamics in one sample."""
    Mi = _inv3(M)
    return tuple(Mi[r][0] * b[0] + Mi[r][1] * b[1] + Mi[r][2] * b[2] for r in range(3))
