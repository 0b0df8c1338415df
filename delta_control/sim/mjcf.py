"""MJCF of the closed-chain Delta robot, generated from :class:`DeltaParams` (no second copy of
the geometry), plus helpers to put the chain into a configuration and to solve the constrained
inverse dynamics with MuJoCo (the oracle for Eqs 20-21 and the "full" model of Fig. 5).

World frame = the paper's base frame: origin at the base centre, z DOWN, gravity (0, 0, +g).
(MuJoCo's viewer therefore shows the robot standing on its base; that is only the camera.)

Variants
--------
``simplified``  The paper's point-mass model: link 1 (m1 at l1c, I1 about the axis), m2 at each
                elbow, m2 at each rod end on the platform; the rods are massless distance
                constraints |M_i B_i| = l2 (spatial tendons held at length by equality constraints).
``full``        Each leg's link 2 (both parallelogram rods, 2 m2 in all) is a rigid rod body with
                its mass spread uniformly over l2, hinged to the elbow by a universal joint and
                tied to the platform by a ``connect`` (ball) constraint.

Both: the platform moves on three orthogonal slide joints.  The parallelograms' job, besides
holding |M_i B_i| = l2, is to keep the platform's orientation fixed; the slides do exactly that
(orientation is not a coordinate, so tilt is identically zero), and the single rod carries the
same kinetic energy as the pair: both rods' ends move with M_i and B_i because the elbow bar is
parallel to the arm's hinge axis and the platform only translates (docs/modelling.md).
Arm hinges carry the reflected motor inertia gamma^2 I_m as ``armature`` and the joint stops.
The model is written at the home pose (joint ``ref`` = home values) so qpos0 is assembled.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..model import kinematics as kin
from ..model.params import DeltaParams

_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)     # (a plain int: see MjDelta._loop_rows)

VARIANTS = ("simplified", "full")


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _rz(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _r_arm(theta: float) -> np.ndarray:
    """Rotation by theta about the leg frame's -y axis: takes x to u1 = [c theta, 0, s theta]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _f(v) -> str:
    return " ".join(f"{x:.17g}" for x in np.ravel(v))


@dataclass(frozen=True)
class SimSettings:
    """Integrator and constraint settings (justified in docs/modelling.md)."""

    # s: half a 5 kHz servo period.  Semi-implicit Euler lets the position lead by ~v dt / 2
    # (0.70 mm at 7 m/s with dt = 0.2 ms, 0.35 mm at 0.1 ms: measured open loop on the paper's line).
    timestep: float = 1e-4
    # equality constraints: time constant = 2 timesteps (MuJoCo's refsafe lower bound), critically
    # damped, impedance near 1: closure error 0.002-0.004 mm on the 7 m/s line (limit 0.05 mm).
    eq_solref: tuple[float, float] = (2e-4, 1.0)
    eq_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    rod_radius: float = 0.005       # m, visual and the rod's tiny axial inertia (full variant)


def _rod_frame(params: DeltaParams, i: int, theta_home: float, p_home: np.ndarray):
    """Rotation of the rod body (x along the rod at home) relative to the arm body, and the U-joint axes."""
    phi = params.phi[i]
    R_arm = _rz(phi) @ _r_arm(theta_home)
    e = np.array([np.cos(phi), np.sin(phi), 0.0])
    M = params.a * e + params.l1 * (R_arm @ np.array([1.0, 0.0, 0.0]))
    B = p_home + params.b * e
    r0 = R_arm.T @ ((B - M) / np.linalg.norm(B - M))      # rod direction in the arm frame
    y = np.array([0.0, 1.0, 0.0])
    z = np.cross(r0, y)
    z /= np.linalg.norm(z)
    yr = np.cross(z, r0)
    Rr = np.column_stack([r0, yr, z])                      # rod frame in the arm frame
    ax1 = Rr.T @ y                                         # first U axis: parallel to the arm hinge
    ax2 = np.array([0.0, 0.0, 1.0])                        # second U axis: normal to rod and ax1
    return Rr, ax1, ax2


def build_mjcf(params: DeltaParams, variant: str = "full", settings: SimSettings = SimSettings()) -> str:
    """MJCF text for the robot in its home pose."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    P = params
    p_home = np.asarray(P.home, dtype=float)
    th_home = kin.inverse_kinematics_legs(P, p_home[None]).theta1[0]
    s = settings
    eq = f'solref="{_f(s.eq_solref)}" solimp="{_f(s.eq_solimp)}"'
    I_cm = P.I1 - P.m1 * P.l1c ** 2          # link 1 about its centre of mass (parallel-axis theorem)
    small = 1e-7                              # kg m^2: inertia about axes the body never turns about
    point = 1e-13                             # kg m^2: a point mass (MuJoCo needs > 0)
    arms, sites_tendons, equalities, actuators = [], [], [], []
    for i in range(3):
        n = i + 1
        phi = P.phi[i]
        e = np.array([np.cos(phi), np.sin(phi), 0.0])
        Rb = _rz(phi) @ _r_arm(th_home[i])
        jn = P.joint_names[i]
        inner = [f'<joint name="{jn}" type="hinge" axis="0 -1 0" ref="{th_home[i]:.17g}" '
                 f'armature="{P.gear_ratio ** 2 * P.motor_inertia:.17g}" limited="true" '
                 f'range="{P.theta_min:.17g} {P.theta_max:.17g}" solreflimit="{_f(s.eq_solref)}" '
                 f'frictionloss="0" solreffriction="{_f(s.eq_solref)}" solimpfriction="{_f(s.eq_solimp)}"/>',
                 f'<inertial pos="{P.l1c:.17g} 0 0" mass="{P.m1:.17g}" diaginertia="{small} {I_cm:.17g} {I_cm:.17g}"/>',
                 f'<geom type="capsule" fromto="0 0 0 {P.l1:.17g} 0 0" size="0.012" rgba="0.8 0.4 0.1 1"/>',
                 f'<site name="elbow_{n}" pos="{P.l1:.17g} 0 0" size="0.006"/>']
        if variant == "simplified":
            inner.append(f'<body name="elbow_mass_{n}" pos="{P.l1:.17g} 0 0">'
                         f'<inertial pos="0 0 0" mass="{P.m2:.17g}" diaginertia="{point} {point} {point}"/></body>')
        else:
            Rr, ax1, ax2 = _rod_frame(P, i, th_home[i], p_home)
            m = 2.0 * P.m2
            It = m * P.l2 ** 2 / 12.0
            Ia = 0.5 * m * s.rod_radius ** 2
            inner.append(
                f'<body name="rod_{n}" pos="{P.l1:.17g} 0 0" quat="{_f(_quat_from_matrix(Rr))}">'
                f'<joint name="rod_{n}_u1" type="hinge" axis="{_f(ax1)}"/>'
                f'<joint name="rod_{n}_u2" type="hinge" axis="{_f(ax2)}"/>'
                f'<inertial pos="{P.l2 / 2:.17g} 0 0" mass="{m:.17g}" diaginertia="{Ia:.17g} {It:.17g} {It:.17g}"/>'
                f'<geom type="capsule" fromto="0 0 0 {P.l2:.17g} 0 0" size="{s.rod_radius}" rgba="0.6 0.6 0.7 1"/>'
                f'</body>')
            equalities.append(f'<connect name="loop_{n}" body1="rod_{n}" body2="platform" '
                              f'anchor="{P.l2:.17g} 0 0" {eq}/>')
        arms.append(f'<body name="arm_{n}" pos="{_f(P.a * e)}" quat="{_f(_quat_from_matrix(Rb))}">'
                    + "".join(inner) + "</body>")
        actuators.append(f'<motor name="motor_{n}" joint="{jn}" gear="1"/>')
        if variant == "simplified":
            sites_tendons.append(f'<spatial name="rod_{n}" width="0.004"><site site="elbow_{n}"/>'
                                 f'<site site="platform_{n}"/></spatial>')
            equalities.append(f'<tendon name="loop_{n}" tendon1="rod_{n}" polycoef="0 0 0 0 0" {eq}/>')
    plat_mass = P.m_platform + (3.0 * P.m2 if variant == "simplified" else 0.0)
    plat_sites = "".join(f'<site name="platform_{i + 1}" pos="{_f(P.b * np.array([np.cos(f), np.sin(f), 0.0]))}" size="0.005"/>'
                         for i, f in enumerate(P.phi))
    payload = max(P.payload, 1e-9)
    platform = (f'<body name="platform" pos="{_f(p_home)}">'
                + "".join(f'<joint name="platform_{ax}" type="slide" axis="{_f(np.eye(3)[k])}" ref="{p_home[k]:.17g}"/>'
                          for k, ax in enumerate("xyz"))
                + f'<inertial pos="0 0 0" mass="{plat_mass:.17g}" diaginertia="1e-4 1e-4 1e-4"/>'
                + f'<geom type="cylinder" size="{P.b + 0.01:.6g} 0.004" rgba="0.2 0.6 0.9 1"/>'
                + '<site name="tcp" pos="0 0 0" size="0.004"/>' + plat_sites
                + f'<body name="payload" pos="0 0 0.02"><inertial pos="0 0 0" mass="{payload:.17g}" '
                  'diaginertia="1e-5 1e-5 1e-5"/><geom type="box" size="0.02 0.02 0.02" rgba="0.9 0.8 0.2 1"/></body>'
                + "</body>")
    tendon = f"<tendon>{''.join(sites_tendons)}</tendon>" if sites_tendons else ""
    return f"""<mujoco model="delta_{variant}">
  <!-- generated by delta_control.sim.mjcf from the robot parameters; frame: the paper's base frame, z down -->
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{s.timestep:.17g}" gravity="0 0 {P.gravity:.17g}" integrator="implicitfast"
          solver="Newton" iterations="100" ls_iterations="50" tolerance="1e-12" jacobian="dense">
    <flag contact="disable"/>
  </option>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 0 -1.5" dir="0 0 1"/>
    <geom name="base" type="cylinder" size="{P.a + 0.03:.6g} 0.01" pos="0 0 -0.012" rgba="0.3 0.3 0.3 1"/>
    {''.join(arms)}
    {platform}
  </worldbody>
  {tendon}
  <equality>{''.join(equalities)}</equality>
  <actuator>{''.join(actuators)}</actuator>
</mujoco>
"""


class MjDelta:
    """A compiled model with name lookups and configuration helpers."""

    def __init__(self, params: DeltaParams, variant: str = "full", settings: SimSettings = SimSettings()):
        self.params, self.variant, self.settings = params, variant, settings
        self.xml = build_mjcf(params, variant, settings)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        self.arm_q = np.array([m.jnt_qposadr[jid(n)] for n in params.joint_names])
        self.arm_v = np.array([m.jnt_dofadr[jid(n)] for n in params.joint_names])
        self.plat_q = np.array([m.jnt_qposadr[jid(f"platform_{a}")] for a in "xyz"])
        self.plat_v = np.array([m.jnt_dofadr[jid(f"platform_{a}")] for a in "xyz"])
        if variant == "full":
            self.rod_q = np.array([[m.jnt_qposadr[jid(f"rod_{i}_u{k}")] for k in (1, 2)] for i in (1, 2, 3)])
            self.rod_v = np.array([[m.jnt_dofadr[jid(f"rod_{i}_u{k}")] for k in (1, 2)] for i in (1, 2, 3)])
            p_home = np.asarray(params.home, float)
            th_home = kin.inverse_kinematics_legs(params, p_home[None]).theta1[0]
            self._rod = [_rod_frame(params, i, th_home[i], p_home) for i in range(3)]
        self.loop_eq = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"loop_{i}") for i in (1, 2, 3)])
        self._is_loop_eq = np.zeros(max(m.neq, 1), dtype=bool)       # equality id -> one of the loops?
        self._is_loop_eq[self.loop_eq] = True
        self.payload_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.tcp_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        mujoco.mj_forward(m, self.data)

    # ---------------------------------------------------------------- configuration
    def rod_angles(self, theta: np.ndarray, p: np.ndarray) -> np.ndarray:
        """U-joint angles (3, 2) that point each rod from its elbow to B_i (full variant)."""
        P = self.params
        out = np.zeros((3, 2))
        for i in range(3):
            Rr, a1, a2 = self._rod[i]
            phi = P.phi[i]
            e = np.array([np.cos(phi), np.sin(phi), 0.0])
            R_arm = _rz(phi) @ _r_arm(theta[i])
            M = P.a * e + P.l1 * (R_arm @ np.array([1.0, 0.0, 0.0]))
            r = Rr.T @ (R_arm.T @ ((p + P.b * e - M) / np.linalg.norm(p + P.b * e - M)))  # target, rod-home frame
            # r = Rot(a1, q1) Rot(a2, q2) x: the a1 component is kept by Rot(a1, .)
            # Rot(a2, q2) x = [c q2, s q2, 0] must have a1-component r.a1: q2 = beta0 -+ acos(r.a1);
            # the branch nearer 0 is the one continuous with the home pose (q2 = 0)
            beta0 = np.arctan2(a1[1], a1[0])
            w = np.arccos(np.clip(r @ a1, -1.0, 1.0))
            q2 = min((beta0 - w, beta0 + w), key=abs)
            v = np.array([np.cos(q2), np.sin(q2), 0.0])
            vp, rp = v - (v @ a1) * a1, r - (r @ a1) * a1
            q1 = np.arctan2(a1 @ np.cross(vp, rp), vp @ rp)
            out[i] = q1, q2
        return out

    def set_configuration(self, theta, p, data: mujoco.MjData | None = None) -> None:
        """Write an assembled configuration (arm angles theta, platform point p) into qpos."""
        d = self.data if data is None else data
        d.qpos[self.arm_q] = theta
        d.qpos[self.plat_q] = p
        if self.variant == "full":
            d.qpos[self.rod_q.ravel()] = self.rod_angles(np.asarray(theta), np.asarray(p)).ravel()

    def set_payload(self, payload: float) -> None:
        self.model.body_mass[self.payload_body] = max(float(payload), 1e-9)

    # ---------------------------------------------------------------- measures
    def _loop_rows(self, d) -> np.ndarray:
        """The constraint rows of the three loop closures (a lookup against a plain int: numpy
        compares an array with the binding's enum object by object, ~30 us; the servo reads the
        closure error on its loop thread)."""
        n = d.nefc
        rows = d.efc_type[:n] == _EQUALITY
        rows[rows] = self._is_loop_eq[d.efc_id[:n][rows]]
        return rows

    def closure_error(self, data: mujoco.MjData | None = None) -> float:
        """Largest loop-closure violation (m) after mj_forward/mj_step: the equality residuals."""
        d = self.data if data is None else data
        rows = self._loop_rows(d)
        if not rows.any():
            return 0.0
        r = d.efc_pos[: d.nefc][rows]
        return float(np.max(np.linalg.norm(r.reshape(-1, 3), axis=1)) if self.variant == "full" else np.max(np.abs(r)))

    def platform_position(self, data: mujoco.MjData | None = None) -> np.ndarray:
        d = self.data if data is None else data
        return d.qpos[self.plat_q].copy()

    # ---------------------------------------------------------------- constrained inverse dynamics
    def inverse_torques(self, qpos, qvel, qacc, data: mujoco.MjData | None = None):
        """Actuator torques for a consistent (qpos, qvel, qacc): solve
        M qacc + c(q, qdot) = S^T tau + J_eq^T lambda   for tau and lambda
        with MuJoCo's mass matrix (incl. armature), bias forces and equality-constraint Jacobian.
        Returns (tau (3,), lambda, residual norm)."""
        m = self.model
        d = self.data if data is None else data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        Ma = np.zeros(m.nv)
        mujoco.mj_mulM(m, d, Ma, np.asarray(qacc, dtype=float))
        rhs = Ma + d.qfrc_bias
        rows = self._loop_rows(d)
        Jc = d.efc_J[: d.nefc * m.nv].reshape(d.nefc, m.nv)[rows]
        S = np.zeros((3, m.nv))
        S[np.arange(3), self.arm_v] = 1.0
        A = np.vstack([S, Jc]).T
        x, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        return x[:3], x[3:], float(np.linalg.norm(A @ x - rhs))
