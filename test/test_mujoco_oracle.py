"""Eqs 20-21 against MuJoCo's constrained dynamics of the closed chain (an independent
implementation of the same mechanics: its own mass matrix, bias forces and constraint Jacobian)."""
import numpy as np
import pytest

from delta_control.model import kinematics as kin
from delta_control.sim.mjcf import MjDelta, build_mjcf
from delta_control.model.robot import DeltaRobot
from delta_control.control.trajectory import paper_line
from delta_control.tools.validate import fig5, mujoco_torques

ROBOT = DeltaRobot()
P = ROBOT.params


@pytest.fixture(scope="module")
def simplified():
    return MjDelta(P, "simplified")


@pytest.fixture(scope="module")
def full():
    return MjDelta(P, "full")


def random_states(n, seed):
    rng = np.random.default_rng(seed)
    p = np.c_[rng.uniform(-0.15, 0.15, (n, 2)), rng.uniform(0.26, 0.45, n)]
    return p, rng.normal(0, 2.0, (n, 3)), rng.normal(0, 60.0, (n, 3))


def test_models_assemble_without_violation_at_home_and_anywhere(simplified, full):
    for sim in (simplified, full):
        assert sim.closure_error() < 1e-12
        p, _, _ = random_states(20, 1)
        for q in p:
            sim.set_configuration(ROBOT.inverse_kinematics(q), q)
            import mujoco
            mujoco.mj_forward(sim.model, sim.data)
            assert sim.closure_error() < 1e-12
            assert np.allclose(sim.data.site_xpos[sim.tcp_site], q, atol=1e-12)


def test_inverse_dynamics_matches_mujoco_point_mass_chain(simplified):
    """Simplified variant = the paper's mass distribution: agreement to 1e-6 relative (seen: ~1e-11)."""
    p, v, a = random_states(60, 2)
    r = ROBOT.inverse_dynamics(p, v, a, full=True)
    m = simplified.model
    for k in range(len(p)):
        q = np.zeros(m.nq); qd = np.zeros(m.nv); qdd = np.zeros(m.nv)
        q[simplified.arm_q], q[simplified.plat_q] = r.theta[k], p[k]
        qd[simplified.arm_v], qd[simplified.plat_v] = r.theta_dot[k], v[k]
        qdd[simplified.arm_v], qdd[simplified.plat_v] = r.theta_ddot[k], a[k]
        tau, lam, res = simplified.inverse_torques(q, qd, qdd)
        # the joint rates we fed in satisfy MuJoCo's own velocity constraint J_c qdot = 0
        nefc = simplified.data.nefc
        Jc = simplified.data.efc_J[: nefc * m.nv].reshape(nefc, m.nv)
        assert np.abs(Jc @ qd).max() < 1e-12
        assert res < 1e-9
        assert np.abs(tau - r.tau[k]).max() <= 1e-6 * np.abs(r.tau[k]).max()


def test_payload_and_external_force_enter_like_mujoco(simplified):
    """An external force on the platform = MuJoCo's xfrc_applied on the platform body."""
    import mujoco
    p, v, a = random_states(5, 3)
    f = np.array([3.0, -4.0, 12.0])
    m, d = simplified.model, simplified.data
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
    r = ROBOT.inverse_dynamics(p, v, a, f_ext=f, full=True)
    for k in range(len(p)):
        q = np.zeros(m.nq); qd = np.zeros(m.nv); qdd = np.zeros(m.nv)
        q[simplified.arm_q], q[simplified.plat_q] = r.theta[k], p[k]
        qd[simplified.arm_v], qd[simplified.plat_v] = r.theta_dot[k], v[k]
        qdd[simplified.arm_v], qdd[simplified.plat_v] = r.theta_ddot[k], a[k]
        # a force applied to the platform enters the slide equations like -f on the left
        qdd_f = qdd.copy()
        tau0, _, _ = simplified.inverse_torques(q, qd, qdd)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        Ma = np.zeros(m.nv); mujoco.mj_mulM(m, d, Ma, qdd_f)
        rhs = Ma + d.qfrc_bias
        rhs[simplified.plat_v] -= f
        rows = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        Jc = d.efc_J[: d.nefc * m.nv].reshape(d.nefc, m.nv)[rows]
        S = np.zeros((3, m.nv)); S[np.arange(3), simplified.arm_v] = 1
        x = np.linalg.lstsq(np.vstack([S, Jc]).T, rhs, rcond=None)[0]
        assert np.abs(x[:3] - r.tau[k]).max() <= 1e-6 * np.abs(r.tau[k]).max()
        assert not np.allclose(tau0, x[:3])


def test_full_model_agrees_exactly_in_statics(full):
    """At rest, a uniform rod and two half-mass end points have the same potential energy: the
    full model's static torques must equal the simplified model's to solver precision."""
    p, _, _ = random_states(10, 4)
    zero = np.zeros((len(p), 3))
    r = ROBOT.inverse_dynamics(p, zero, zero, full=True)
    for k in range(len(p)):
        m = full.model
        q = np.zeros(m.nq)
        q[full.arm_q], q[full.plat_q] = r.theta[k], p[k]
        q[full.rod_q.ravel()] = full.rod_angles(r.theta[k], p[k]).ravel()
        tau, _, res = full.inverse_torques(q, np.zeros(m.nv), np.zeros(m.nv))
        assert np.abs(tau - r.tau[k]).max() < 1e-9


def test_fig5_model_tracks_full_model_within_a_few_percent():
    """The paper's claim ('matches very well'): on its 7 m/s lines the simplified torques stay
    within 8 % of peak of the distributed-mass model, and both show the same peaks."""
    out, rows = fig5(rate_hz=1000.0)
    for r in rows:
        assert r["max_diff_pct"] < 8.0
        assert 10.0 < r["peak_full_Nm"] < 60.0
    # symmetric legs 1 and 3 carry mirror torques on the x line
    x = out["x"]
    assert np.allclose(x["model"][:, 0], x["model"][:, 2], atol=1e-9)


def test_mjcf_is_generated_from_params_and_rejects_unknown_variant():
    xml = build_mjcf(P, "full")
    assert f'{P.l2:.17g}' in xml and 'armature' in xml
    with pytest.raises(ValueError, match="variant"):
        build_mjcf(P, "cad")
