"""Each erratum in docs/paper_errata.md, shown numerically: the printed form fails an independent
check, the corrected form (what the code uses) passes it."""
import numpy as np

from delta_control.model import kinematics as kin
from delta_control.model.robot import DeltaRobot

ROBOT = DeltaRobot()
P = ROBOT.params


def path(t):
    c, A, w = np.array([0.03, -0.02, 0.34]), np.array([0.1, 0.08, 0.05]), np.array([6.0, 9.0, 4.0])
    return c + A * np.sin(w * t[:, None]), A * w * np.cos(w * t[:, None]), -A * w * w * np.sin(w * t[:, None])


def fd_passive(t, h=1e-6):
    (t2p, t3p), (t2m, t3m) = ROBOT.passive_angles(path(t + h)[0]), ROBOT.passive_angles(path(t - h)[0])
    return (t2p - t2m) / (2 * h), (t3p - t3m) / (2 * h)


def errata_eq9(t):
    """Relative error of Eq 9's theta3_dot, printed (global p_dot_2) vs corrected (leg frame)."""
    p, v, _ = path(t)
    _, fd3 = fd_passive(t)
    legs = kin.inverse_kinematics_legs(P, p)
    printed = -v[:, 1:2] / (P.l2 * np.sin(legs.theta3))
    _, _, corrected = ROBOT.joint_velocities(p, v, passive=True)
    scale = np.abs(fd3).max()
    return np.abs(printed - fd3).max() / scale, np.abs(corrected - fd3).max() / scale


def test_eq9_needs_leg_frame_velocity():
    printed, corrected = errata_eq9(np.linspace(0, 1, 50))
    assert corrected < 1e-6 and printed > 0.1


def test_eq6_third_term_is_omega3_cross_u2():
    """Eq 6 with u_3i read as u_2i reproduces the platform velocity (leg frame)."""
    t = np.linspace(0, 1, 30)
    p, v, _ = path(t)
    legs = kin.inverse_kinematics_legs(P, p)
    td, t2d, t3d = ROBOT.joint_velocities(p, v, passive=True)
    t1, t2, t3 = legs.theta1, legs.theta2, legs.theta3
    psi = t1 + t2
    u1 = np.stack([np.cos(t1), 0 * t1, np.sin(t1)], -1)
    u2 = np.stack([np.sin(t3) * np.cos(psi), np.cos(t3), np.sin(t3) * np.sin(psi)], -1)
    y = np.array([0.0, -1.0, 0.0])
    w1 = td[..., None] * y
    w2 = (td + t2d)[..., None] * y
    w3 = t3d[..., None] * np.stack([np.sin(psi), 0 * psi, -np.cos(psi)], -1)
    lhs = P.l1 * np.cross(w1, u1) + P.l2 * np.cross(w2, u2) + P.l2 * np.cross(w3, u2)
    c, s = np.cos(P.phi), np.sin(P.phi)
    v_leg = np.stack([c * v[:, :1] + s * v[:, 1:2], -s * v[:, :1] + c * v[:, 1:2], np.broadcast_to(v[:, 2:3], (len(t), 3))], -1)
    assert np.abs(lhs - v_leg).max() < 1e-9


def energy_residual(arm_mass_term, elbow_lever):
    """max |tau . theta_dot - dE/dt| / max|power| with the model's torques and an energy whose
    arm inertia uses `arm_mass_term` * l1^2 and whose rod-end potential uses `elbow_lever`."""
    t = np.linspace(0, 1, 60)
    h = 1e-5

    def E(tt):
        p, v, _ = path(tt)
        th = ROBOT.inverse_kinematics(p)
        td = ROBOT.joint_velocities(p, v)
        Mp = P.m_platform + P.payload + 3 * P.m2
        Ia = P.gear_ratio ** 2 * P.motor_inertia + P.I1 + arm_mass_term * P.l1 ** 2
        U = -Mp * P.gravity * p[:, 2] - (P.gravity * (P.m1 * P.l1c + P.m2 * elbow_lever) * np.sin(th)).sum(1)
        return 0.5 * Mp * (v ** 2).sum(1) + 0.5 * Ia * (td ** 2).sum(1) + U

    p, v, a = path(t)
    power = (ROBOT.inverse_dynamics(p, v, a) * ROBOT.joint_velocities(p, v)).sum(1)
    return np.abs(power - (E(t + h) - E(t - h)) / (2 * h)).max() / np.abs(power).max()


def test_eq19_arm_inertia_is_m2_l1_squared_and_eq18_lever_is_l1():
    assert energy_residual(P.m2, P.l1) < 1e-6          # Eq 21's terms: energy balances
    assert energy_residual(P.m1, P.l1) > 1e-2          # Eq 19 as printed (m1 l1^2)
    assert energy_residual(P.m2, P.l1c) > 1e-3         # Eq 18 as printed (U_2i with l1c)


def test_eq10_F_is_the_actuator_force_on_the_platform():
    """F = J^T tau is what the arms push on the platform; Eq 20's f is the load on it: F = -f."""
    p = np.array([0.02, 0.03, 0.36])
    f = np.array([5.0, -3.0, 8.0])
    z = np.zeros(3)
    dtau = ROBOT.inverse_dynamics(p, z, z, f_ext=f) - ROBOT.inverse_dynamics(p, z, z)
    assert np.allclose(ROBOT.jacobian(p).T @ dtau, -f, atol=1e-9)
