"""The URDF (model/description.py) checked by another library: MuJoCo's URDF parser loads it, and
its own forward kinematics, with the arm angles and the passive angles we publish, puts every
forearm's end on its platform attachment.  Our /tf (link_poses) agrees with MuJoCo's bodies."""
import math

import mujoco
import numpy as np
import pytest

from delta_control.model import description as d
from delta_control.model import kinematics as kin
from delta_control.model.fastpath import FastDelta
from delta_control.model.params import DeltaParams

P = DeltaParams.default()
FAST = FastDelta(P)


def _angles(theta):
    ang, _ = d.passive_joints(FAST, theta)
    return dict(zip(P.joint_names, theta), **dict(zip(d.PASSIVE, ang)))
UP = np.diag([1.0, -1.0, -1.0])          # delta_base (z down) in base_link (z up): pi about x


def _workspace_points(n, seed=3):
    """n random points the controller accepts (usable workspace)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.2, 0.5)])
        code, *_ = kin.workspace_check(P, p[None])
        if code[0] == 0:
            out.append(p)
    return out


def _load():
    m = mujoco.MjModel.from_xml_string(d.build_urdf(P))
    return m, mujoco.MjData(m)


def test_mujoco_loads_the_urdf_with_the_three_actuated_joints_and_their_limits():
    m, _ = _load()
    names = [m.joint(i).name for i in range(m.njnt)]
    assert set(P.joint_names) <= set(names) and len(names) == 3 + 8      # + 3 x 2 elbow, 2 wrist
    for n in P.joint_names:
        j = m.joint(n)
        assert j.limited[0] and np.allclose(j.range, [P.theta_min, P.theta_max])
    # masses: two arms' worth of link 1 and rods as in config/delta.yaml, the platform and payload
    total = float(np.sum(m.body_mass))
    expect = 3 * (P.m1 + 2 * P.m2) + P.m_platform + P.payload + 5 * d.TOKEN_MASS
    assert total == pytest.approx(expect, rel=1e-9)


def test_every_forearm_ends_on_its_platform_attachment_at_100_workspace_points():
    m, data = _load()
    adr = {m.joint(i).name: m.jnt_qposadr[i] for i in range(m.njnt)}
    worst = 0.0
    for p in _workspace_points(100):
        theta = kin.inverse_kinematics_legs(P, p[None]).theta1[0]
        angles = _angles(theta)
        for name, q in angles.items():
            data.qpos[adr[name]] = q
        mujoco.mj_kinematics(m, data)
        for i, phi in enumerate(P.phi):
            b = data.body(f"forearm_{i + 1}")
            end = b.xpos + b.xmat.reshape(3, 3) @ np.array([P.l2, 0.0, 0.0])
            attach = UP @ (p + P.b * np.array([math.cos(phi), math.sin(phi), 0.0]))
            worst = max(worst, float(np.linalg.norm(end - attach)))
        mount = data.body("platform_mount_1")
        R = UP.T @ mount.xmat.reshape(3, 3)            # the platform only translates: its frame is delta_base's
        assert np.allclose(R @ np.array([[math.cos(-P.phi[0]), -math.sin(-P.phi[0]), 0],
                                         [math.sin(-P.phi[0]), math.cos(-P.phi[0]), 0], [0, 0, 1]]),
                           np.eye(3), atol=1e-9)
    assert worst < 1e-4, f"{1e3 * worst:.4f} mm"


def test_our_link_transforms_are_mujocos_body_poses():
    m, data = _load()
    tree = d.robot_tree(P)
    adr = {m.joint(i).name: m.jnt_qposadr[i] for i in range(m.njnt)}
    for p in _workspace_points(10, seed=8):
        theta = kin.inverse_kinematics_legs(P, p[None]).theta1[0]
        angles = _angles(theta)
        for name, q in angles.items():
            data.qpos[adr[name]] = q
        mujoco.mj_kinematics(m, data)
        poses = d.link_poses(tree, angles)
        for b in range(1, m.nbody):
            name = m.body(b).name
            R, t = poses[name]
            assert np.allclose(t, data.xpos[b], atol=1e-12) and np.allclose(R, data.xmat[b].reshape(3, 3), atol=1e-12)
        # the platform link sits at the FK point, in the delta_base frame
        Rb, tb = poses["delta_base"]
        Rp, tp = poses["platform"]
        assert np.allclose(Rb.T @ (tp - tb), p, atol=1e-12) and np.allclose(Rb.T @ Rp, np.eye(3), atol=1e-12)


def test_passive_joints_are_the_batch_kinematics_and_their_rates_its_time_derivative():
    assert d.robot_tree(P).passive == d.PASSIVE
    rng = np.random.default_rng(5)
    for p in _workspace_points(20, seed=11):
        legs = kin.inverse_kinematics_legs(P, p[None])
        theta = legs.theta1[0]
        ang = dict(zip(d.PASSIVE, d.passive_joints(FAST, theta)[0]))
        for i in range(3):                              # Eq 4 of the batch code (numpy), another path
            assert ang[f"elbow_{i + 1}_hinge"] == pytest.approx(legs.theta2[0, i], abs=1e-12)
            assert ang[f"elbow_{i + 1}_tilt"] == pytest.approx(math.pi / 2 - legs.theta3[0, i], abs=1e-12)
        w = rng.normal(size=3)
        h = 1e-7
        a = d.passive_joints(FAST, theta - h * w)[0]
        b = d.passive_joints(FAST, theta + h * w)[0]
        rates = d.passive_joints(FAST, theta, w)[1]
        for k in range(len(d.PASSIVE)):
            assert rates[k] == pytest.approx((b[k] - a[k]) / (2 * h), abs=1e-5), d.PASSIVE[k]


def test_quaternion_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = d.axis_rotation(axis, rng.uniform(-math.pi, math.pi))
        x, y, z, w = d.quaternion(R)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())                # MuJoCo: (w, x, y, z)
        assert np.allclose([w, x, y, z], q, atol=1e-12) or np.allclose([w, x, y, z], -q, atol=1e-12)


def test_the_tf_rotations_are_the_joint_transforms():
    tree = d.robot_tree(P)
    rng = np.random.default_rng(2)
    for j, q0, axis in d.moving_joint_rotations(tree):
        a = rng.uniform(-3, 3)
        R, _ = d.joint_transform(j, a)
        assert np.allclose(d.rotated(q0, axis, a), d.quaternion(R), atol=1e-12) or \
            np.allclose(d.rotated(q0, axis, a), -np.array(d.quaternion(R)), atol=1e-12)
