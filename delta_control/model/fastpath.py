"""Lean single-sample model for the real-time loop: plain floats and ``math``, no numpy.

The same equations as :mod:`kinematics` and :mod:`dynamics` (Park et al. 2013, Eqs 4-5, 8-9,
11, 20-21, errata applied), written for one sample so that a call costs microseconds, not the
~1 us per numpy call a batch path pays.  ``test/test_model.py::test_single_sample_path_equals_batch``
checks every output against the batch code.  Units: m, rad, s, N m.

The kernels (:func:`ik3`, :func:`inverse_dynamics3`, :func:`fk3`) are plain Python functions of
floats and a constants sequence ``K`` (:func:`constants`); they return a status (0: a solution)
instead of raising, so that ``model/compiled.py`` can compile these same functions with numba
(one copy of each equation: the compiled path is this source, JIT-compiled).  Run by CPython
they are the reference path; :class:`FastDelta` turns a status into the WorkspaceError it means.
"""
from __future__ import annotations

import math

from .kinematics import WorkspaceError
from .params import DeltaParams

try:                                      # numba compiles what calls these (model/compiled.py);
    from numba.extending import register_jitable      # run from Python they stay plain Python
except ImportError:                       # (no numba: the Python path, model/compiled.py says so)
    def register_jitable(fn):
        return fn

_acos, _atan2, _sin, _cos, _sqrt = math.acos, math.atan2, math.sin, math.cos, math.sqrt

# K: the constants of one parameter set (constants()), by index
_L1, _L2, _BMA, _L1SQ_L2SQ, _TWO_L1L2, _MP, _IA, _G, _GRAV, _A, _B = range(6, 17)
# statuses
OK, UNREACHABLE, STRETCHED, PARALLEL, COLLINEAR, NO_CLOSURE = 0, 1, 2, 3, 4, 5


def constants(params: DeltaParams) -> tuple:
    """K for the kernels: cos, sin of each leg's phi (0..5), then l1, l2, b - a, l1^2 + l2^2,
    2 l1 l2, the platform's mass with payload, the arm's inertia and gravity term, g, a, b."""
    cs = []
    for f in params.phi:
        cs += [math.cos(f), math.sin(f)]
    return (*cs, params.l1, params.l2, params.b - params.a, params.l1 ** 2 + params.l2 ** 2,
            2.0 * params.l1 * params.l2, params.mp_total, params.arm_inertia, params.arm_gravity, params.gravity,
            params.a, params.b)


@register_jitable
def ik_leg(K, i, x, y, z):
    """Eqs 4-5 for leg i (0..2), the one copy every path uses: (status, theta1, and the
    intermediates the rates need).  |cos theta3| = 1 (the rod along the joint axis) is
    unreachable; cos theta2 = +-1 (arm and rod aligned) is a valid IK solution."""
    c, s = K[2 * i], K[2 * i + 1]
    l1, l2 = K[_L1], K[_L2]
    b1 = c * x + s * y + K[_BMA]                               # Eq 4 (leg frame)
    b2 = -s * x + c * y
    c3 = b2 / l2
    if not -1.0 < c3 < 1.0:
        return UNREACHABLE, 0.0, b1, c3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    s3 = math.sqrt(1.0 - c3 * c3)
    c2 = (b1 * b1 + b2 * b2 + z * z - K[_L1SQ_L2SQ]) / (K[_TWO_L1L2] * s3)
    if not -1.0 <= c2 <= 1.0:
        return UNREACHABLE, 0.0, b1, c3, s3, c2, 0.0, 0.0, 0.0, 0.0, 0.0
    s2 = math.sqrt(1.0 - c2 * c2)
    l2s3 = l2 * s3
    g1 = l1 + l2s3 * c2
    g2 = l2s3 * s2
    sn, cn = -g2 * b1 + g1 * z, g1 * b1 + g2 * z              # Eq 5's atan2 arguments
    return OK, math.atan2(sn, cn), b1, c3, s3, c2, s2, l2s3, g2, sn, cn


def ik3(K, x, y, z):
    """(status, t1, t2, t3): arm angles (rad) of the platform point (x, y, z) m; status n > 0:
    leg n - 1 ... (UNREACHABLE * 10 + leg)."""
    r0 = ik_leg(K, 0, x, y, z)
    if r0[0] != OK:
        return 10.0, 0.0, 0.0, 0.0
    r1 = ik_leg(K, 1, x, y, z)
    if r1[0] != OK:
        return 11.0, 0.0, 0.0, 0.0
    r2 = ik_leg(K, 2, x, y, z)
    if r2[0] != OK:
        return 12.0, 0.0, 0.0, 0.0
    return 0.0, r0[1], r1[1], r2[1]


@register_jitable
def leg_step(K, i, x, y, z, vx, vy, vz, ax, ay, az):
    """One leg of the pipeline: IK (Eqs 4-5), rates (8-9), acceleration (11), and the constraint
    vector d_i = B_i - M_i and Eq 21's bracket: (status, t1, c1, s1, t1d, t1dd, dx, dy, dz, br).
    cos/sin of the angles come straight from their definitions (one atan2 for theta1 itself)."""
    c, s = K[2 * i], K[2 * i + 1]
    l1, l2 = K[_L1], K[_L2]
    st, t1, b1, c3, s3, c2, s2, l2s3, g2, sn, cn = ik_leg(K, i, x, y, z)
    if st != OK:
        return st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if s2 == 0.0:                                              # stretched: Eq 8's rate undefined
        return STRETCHED, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r = 1.0 / math.sqrt(sn * sn + cn * cn)
    c1, s1 = cn * r, sn * r
    cp, sp = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2              # psi = theta1 + theta2
    ux, uz = cp * s3, sp * s3                                   # rod direction u2 = [ux, c3, uz]
    inv_jq = 1.0 / (l1 * s2 * s3)                               # diag(J_q)^-1, Eq 8
    v1, v2 = c * vx + s * vy, -s * vx + c * vy                  # R^T p_dot (Eq 9 erratum)
    t1d = (ux * v1 + c3 * v2 + uz * vz) * inv_jq                # Eq 8
    t3d = -v2 / l2s3                                            # Eq 9
    t2d = (-v1 * c1 - vz * s1 + l2 * c2 * c3 * t3d) / g2 - t1d
    psid = t1d + t2d
    # Eq 11: (u2_dot . v_leg + u2 . a_leg - jq_dot theta_dot) / jq
    c3t3d, s3psid = c3 * t3d, s3 * psid
    dux = c3t3d * cp - s3psid * sp
    duz = c3t3d * sp + s3psid * cp
    jqd = l1 * (c2 * s3 * t2d + s2 * c3t3d)
    a1, a2 = c * ax + s * ay, -s * ax + c * ay
    t1dd = (dux * v1 - t3d * s3 * v2 + duz * vz + ux * a1 + c3 * a2 + uz * az - jqd * t1d) * inv_jq
    return OK, t1, c1, s1, t1d, t1dd, l2 * (ux * c - c3 * s), l2 * (ux * s + c3 * c), l2 * uz, b1 * s1 - z * c1


def inverse_dynamics3(K, x, y, z, vx, vy, vz, ax, ay, az, fx, fy, fz):
    """The paper's procedure for one sample: (status, theta 1-3, theta_dot 1-3, theta_ddot 1-3,
    tau 1-3) for platform position (m), velocity (m/s), acceleration (m/s^2) and an external
    force on the platform (N).  status: 0, or 10 * cause + leg (cause UNREACHABLE, STRETCHED),
    or PARALLEL."""
    L0 = leg_step(K, 0, x, y, z, vx, vy, vz, ax, ay, az)
    L1 = leg_step(K, 1, x, y, z, vx, vy, vz, ax, ay, az)
    L2 = leg_step(K, 2, x, y, z, vx, vy, vz, ax, ay, az)
    for n, L in ((0, L0), (1, L1), (2, L2)):
        if L[0] != OK:
            return (10.0 * L[0] + n, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _, t1, c1, s1, t1d, t1dd, d1x, d1y, d1z, br1 = L0
    _, t2, c2, s2, t2d, t2dd, d2x, d2y, d2z, br2 = L1
    _, t3, c3, s3, t3d, t3dd, d3x, d3y, d3z, br3 = L2
    # --- Eq 20: solve [d1 d2 d3] (2 lambda) = mp (a - g e_z) - f by Cramer's rule
    mp = K[_MP]
    wx, wy, wz = mp * ax - fx, mp * ay - fy, mp * (az - K[_GRAV]) - fz
    # columns are d_i; det of [d1 d2 d3] = d1 . (d2 x d3)
    cx, cy, cz = d2y * d3z - d2z * d3y, d2z * d3x - d2x * d3z, d2x * d3y - d2y * d3x
    det = d1x * cx + d1y * cy + d1z * cz
    if abs(det) < 1e-12:
        return (float(PARALLEL), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    k = -K[_L1] / det                      # -2 l1 * (1/2) / det: Eq 21's factor with Cramer's 1/det
    lam1 = wx * cx + wy * cy + wz * cz
    lam2 = wx * (d3y * d1z - d3z * d1y) + wy * (d3z * d1x - d3x * d1z) + wz * (d3x * d1y - d3y * d1x)
    lam3 = wx * (d1y * d2z - d1z * d2y) + wy * (d1z * d2x - d1x * d2z) + wz * (d1x * d2y - d1y * d2x)
    # --- Eq 21: tau_i = Ia th_dd - (m1 l1c + m2 l1) g c th - 2 l1 lambda_i [b1 s th - p3 c th]
    Ia, G = K[_IA], K[_G]
    return (0.0, t1, t2, t3, t1d, t2d, t3d, t1dd, t2dd, t3dd,
            Ia * t1dd - G * c1 + k * lam1 * br1, Ia * t2dd - G * c2 + k * lam2 * br2, Ia * t3dd - G * c3 + k * lam3 * br3)


def fk3(K, t1, t2, t3):
    """(status, x, y, z): the platform point (m) of arm angles (rad), the working (lower)
    assembly mode; status COLLINEAR or NO_CLOSURE where there is none."""
    l1, l2, a, b = K[_L1], K[_L2], K[_A], K[_B]
    r = a + l1 * math.cos(t1) - b
    x1, y1, z1 = r * K[0], r * K[1], l1 * math.sin(t1)
    r = a + l1 * math.cos(t2) - b
    x2, y2, z2 = r * K[2], r * K[3], l1 * math.sin(t2)
    r = a + l1 * math.cos(t3) - b
    x3, y3, z3 = r * K[4], r * K[5], l1 * math.sin(t3)
    ex0, ex1, ex2 = x2 - x1, y2 - y1, z2 - z1
    d = math.sqrt(ex0 * ex0 + ex1 * ex1 + ex2 * ex2)
    ex0, ex1, ex2 = ex0 / d, ex1 / d, ex2 / d
    q0, q1, q2 = x3 - x1, y3 - y1, z3 - z1
    i = ex0 * q0 + ex1 * q1 + ex2 * q2
    ey0, ey1, ey2 = q0 - i * ex0, q1 - i * ex1, q2 - i * ex2
    j = math.sqrt(ey0 * ey0 + ey1 * ey1 + ey2 * ey2)
    if j < 1e-12:
        return float(COLLINEAR), 0.0, 0.0, 0.0
    ey0, ey1, ey2 = ey0 / j, ey1 / j, ey2 / j
    ez0, ez1, ez2 = ex1 * ey2 - ex2 * ey1, ex2 * ey0 - ex0 * ey2, ex0 * ey1 - ex1 * ey0
    xx = d / 2.0
    yy = (i * i + j * j) / (2.0 * j) - i * xx / j
    z2_ = l2 * l2 - xx * xx - yy * yy
    if z2_ < 0.0:
        return float(NO_CLOSURE), 0.0, 0.0, 0.0
    zz = math.sqrt(z2_)
    if ez2 < 0.0:                # pick the solution with the larger base-frame z (platform below)
        zz = -zz
    return (0.0, x1 + xx * ex0 + yy * ey0 + zz * ez0, y1 + xx * ex1 + yy * ey1 + zz * ez1,
            z1 + xx * ex2 + yy * ey2 + zz * ez2)


def _where(x, y, z) -> str:
    return f"point ({x:.4f}, {y:.4f}, {z:.4f}) m"


def raise_status(status: float, what: str, args) -> None:
    """The WorkspaceError a kernel's status means (`args`: its inputs, for the message)."""
    st = int(status)
    if what == "fk":
        if st == COLLINEAR:
            raise WorkspaceError("forward kinematics: elbow centres are collinear")
        raise WorkspaceError(f"forward kinematics: arm angles ({args[0]:.4f}, {args[1]:.4f}, {args[2]:.4f}) rad "
                             "cannot close the loops")
    where = _where(*args[:3])
    if st == PARALLEL:
        raise WorkspaceError(f"{where} is a parallel singularity")
    cause, leg = divmod(st, 10)
    if cause == STRETCHED:
        raise WorkspaceError(f"{where}: leg {leg + 1} stretched (serial singularity): its joint rate is undefined "
                             "(Eq 8)")
    raise WorkspaceError(f"{where} unreachable by leg {leg + 1}")


class FastDelta:
    """Single-sample Delta model.  Construct once per parameter set (payload changes: rebuild).
    Its calls run the kernels above in CPython (the reference); compiled.CompiledDelta runs them
    compiled."""

    __slots__ = ("P", "K", "legs", "l1", "l2", "bma", "mp", "Ia", "G", "g")
    compiled = False

    def __init__(self, params: DeltaParams):
        self.P = params
        self.K = constants(params)
        self.legs = tuple((math.cos(f), math.sin(f)) for f in params.phi)
        self.l1, self.l2 = params.l1, params.l2
        self.bma = params.b - params.a
        self.mp, self.Ia, self.G, self.g = params.mp_total, params.arm_inertia, params.arm_gravity, params.gravity

    # ------------------------------------------------------------ IK (Eqs 4-5)
    def ik(self, x: float, y: float, z: float):
        """Arm angles (t1, t2, t3) in rad for platform point (x, y, z) m; raises WorkspaceError."""
        r = ik3(self.K, x, y, z)
        if r[0]:
            raise_status(r[0], "ik", (x, y, z))
        return r[1], r[2], r[3]

    # ------------------------------------------------------------ full pipeline
    def inverse_dynamics(self, p, v, a, f=None):
        """The paper's procedure for one sample.

        p, v, a: platform position (m), velocity (m/s), acceleration (m/s^2), 3-sequences;
        f: external force on the platform (N) or None.
        Returns (theta, theta_dot, theta_ddot, tau), each a 3-tuple of floats.
        """
        fx, fy, fz = (0.0, 0.0, 0.0) if f is None else f
        r = inverse_dynamics3(self.K, p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], fx, fy, fz)
        if r[0]:
            raise_status(r[0], "id", p)
        return (r[1], r[2], r[3]), (r[4], r[5], r[6]), (r[7], r[8], r[9]), (r[10], r[11], r[12])

    # ------------------------------------------------------------ FK
    def fk(self, t1: float, t2: float, t3: float):
        """Platform point (x, y, z) m for arm angles (rad); the working (lower) assembly mode."""
        r = fk3(self.K, t1, t2, t3)
        if r[0]:
            raise_status(r[0], "fk", (t1, t2, t3))
        return r[1], r[2], r[3]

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
