"""The robot as a kinematic tree: the URDF that RViz, MoveIt and robot_state_publisher load, and
the transform of every joint of it from the measured arm angles (what /tf carries).  No ROS.

The closed chain is broken at the platform, as usual for a Delta: each leg is a serial chain
base -> upper arm (``joint_i``, actuated) -> elbow (``elbow_i_hinge``, parallel to the arm's
axis: the parallelogram's hinge, angle theta2_i of Eq 4) -> forearm (``elbow_i_tilt``: the rods'
tilt out of the arm's plane, pi/2 - theta3_i), whose end is the platform attachment B_i.  The
platform hangs from leg 1's forearm end through two passive joints (``wrist_1_tilt``,
``wrist_1_hinge``) whose angles undo the elbow's, so that it only translates, as the
parallelograms make it; legs 2 and 3 end free, at B_2 and B_3 (the loop closures a tree cannot
hold).  Every passive angle comes from the kinematics (Eqs 4-5) of the measured arm angles.

Frames: ``base_link`` has z up (REP-103); ``delta_base`` is the paper's base frame (z down,
rotated pi about x), the frame of every Cartesian topic.  Lengths, masses and inertias are
config/delta.yaml's, as in the MJCF (sim/mjcf.py, variant ``full``): link 1 with m1 at l1c and
I1 about the motor axis, each forearm a uniform rod of 2 m2 (both parallelogram rods), the
platform m_platform, the payload robot.payload.  URDF has no rotor inertia: the reflected
gamma^2 I_m of the drives is not in it.  The elbow and wrist crosses carry a token 1 g
(a link that moves needs an inertia in MuJoCo and KDL).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinematics import WorkspaceError
from .params import DeltaParams

TOKEN_MASS = 1e-3           # kg, the massless crosses of the universal joints
TOKEN_INERTIA = 1e-8        # kg m^2
ROD_RADIUS = 0.005          # m, as sim/mjcf.py's SimSettings.rod_radius
ROOT = "base_link"


@dataclass(frozen=True)
class Joint:
    """One URDF joint: parent -> child at `xyz`, `rpy` (fixed angles, rad) then a rotation by the
    joint's angle about `axis` (child frame).  kind: revolute (actuated), continuous (passive),
    fixed."""
    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)


@dataclass(frozen=True)
class Inertial:
    mass: float
    com: tuple[float, float, float]
    diag: tuple[float, float, float]


@dataclass(frozen=True)
class RobotTree:
    """The tree as data: the URDF is written from it and /tf is computed from it."""
    joints: tuple[Joint, ...]
    inertials: dict
    visuals: dict                  # link -> (length along x, radius) of a rod drawn along its x axis
    base_frame: str
    platform_frame: str

    @property
    def actuated(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.kind == "revolute")

    @property
    def passive(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.kind == "continuous")

    @property
    def links(self) -> tuple[str, ...]:
        return (ROOT, *(j.child for j in self.joints))


def robot_tree(P: DeltaParams, base_frame: str = "delta_base", platform_frame: str = "platform") -> RobotTree:
    """The Delta as a tree (see the module docstring), from the robot parameters."""
    up = (math.pi, 0.0, 0.0)                   # base_link (z up) -> the paper's base frame (z down)
    j = [Joint(f"{ROOT}_to_{base_frame}", "fixed", ROOT, base_frame, (0.0, 0.0, 0.0), up)]
    hinge, tilt = (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)      # the arm axis is the leg frame's -y (sim/mjcf.py)
    I_cm = P.I1 - P.m1 * P.l1c ** 2
    m_rod = 2.0 * P.m2
    inertial = {}
    visual = {}
    for i, phi in enumerate(P.phi):
        n, arm = i + 1, P.joint_names[i]
        j += [Joint(arm, "revolute", base_frame, f"upper_arm_{n}", (P.a * math.cos(phi), P.a * math.sin(phi), 0.0),
                    (0.0, 0.0, phi), hinge),
              Joint(f"elbow_{n}_hinge", "continuous", f"upper_arm_{n}", f"elbow_{n}", (P.l1, 0.0, 0.0), axis=hinge),
              Joint(f"elbow_{n}_tilt", "continuous", f"elbow_{n}", f"forearm_{n}", (0.0, 0.0, 0.0), axis=tilt)]
        inertial[f"upper_arm_{n}"] = Inertial(P.m1, (P.l1c, 0.0, 0.0), (TOKEN_INERTIA, I_cm, I_cm))
        inertial[f"elbow_{n}"] = Inertial(TOKEN_MASS, (0.0, 0.0, 0.0), (TOKEN_INERTIA,) * 3)
        It = m_rod * P.l2 ** 2 / 12.0
        inertial[f"forearm_{n}"] = Inertial(m_rod, (P.l2 / 2, 0.0, 0.0), (0.5 * m_rod * ROD_RADIUS ** 2, It, It))
        visual[f"upper_arm_{n}"] = (P.l1, 0.012)
        visual[f"forearm_{n}"] = (P.l2, ROD_RADIUS)
    j += [Joint("wrist_1_tilt", "continuous", "forearm_1", "wrist_1", (P.l2, 0.0, 0.0), axis=tilt),
          Joint("wrist_1_hinge", "continuous", "wrist_1", "platform_mount_1", (0.0, 0.0, 0.0), axis=hinge),
          Joint(f"platform_mount_1_to_{platform_frame}", "fixed", "platform_mount_1", platform_frame,
                (-P.b, 0.0, 0.0), (0.0, 0.0, -P.phi[0])),
          Joint(f"{platform_frame}_to_payload", "fixed", platform_frame, "payload", (0.0, 0.0, 0.02))]
    inertial["wrist_1"] = Inertial(TOKEN_MASS, (0.0, 0.0, 0.0), (TOKEN_INERTIA,) * 3)
    inertial["platform_mount_1"] = Inertial(TOKEN_MASS, (0.0, 0.0, 0.0), (TOKEN_INERTIA,) * 3)
    inertial[platform_frame] = Inertial(P.m_platform, (0.0, 0.0, 0.0), (1e-4, 1e-4, 1e-4))
    if P.payload > 0:
        inertial["payload"] = Inertial(P.payload, (0.0, 0.0, 0.0), (1e-5, 1e-5, 1e-5))
    return RobotTree(tuple(j), inertial, visual, base_frame, platform_frame)


PASSIVE = ("elbow_1_hinge", "elbow_1_tilt", "elbow_2_hinge", "elbow_2_tilt", "elbow_3_hinge", "elbow_3_tilt",
           "wrist_1_tilt", "wrist_1_hinge")


def passive_joints(fast, theta, theta_dot=(0.0, 0.0, 0.0)):
    """The passive joints' angles (rad) and rates (rad/s) for measured arm angles and rates,
    each a tuple in PASSIVE's order, from the kinematics (FK, then Eqs 4 and 9: ``fast`` is the
    model's FastDelta); None where the pose has no solution.  hinge = theta2, tilt = pi/2 -
    theta3; the wrist's undo leg 1's elbow (the platform only translates)."""
    try:
        t2, t3, t2d, t3d = fast.passive(theta, theta_dot)
    except WorkspaceError:
        return None
    half = 0.5 * math.pi
    ang = (t2[0], half - t3[0], t2[1], half - t3[1], t2[2], half - t3[2], t3[0] - half, -(theta[0] + t2[0]))
    rate = (t2d[0], -t3d[0], t2d[1], -t3d[1], t2d[2], -t3d[2], t3d[0], -(theta_dot[0] + t2d[0]))
    return ang, rate


# ---------------------------------------------------------------- rigid transforms
def _rot_rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_rotation(axis, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s, C = math.cos(angle), math.sin(angle), 1.0 - math.cos(angle)
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        return ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    k = int(np.argmax([R[0, 0], R[1, 1], R[2, 2]]))
    i, j, m = k, (k + 1) % 3, (k + 2) % 3
    s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[m] = (R[m, i] + R[i, m]) / s
    q[3] = (R[m, j] - R[j, m]) / s
    return tuple(q)


def joint_transform(jt: Joint, angle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the child frame in the parent frame at this joint angle."""
    R = _rot_rpy(*jt.rpy)
    if jt.kind != "fixed":
        R = R @ axis_rotation(jt.axis, angle)
    return R, np.array(jt.xyz, dtype=float)


def moving_joint_rotations(tree: RobotTree):
    """For /tf: (joint, origin quaternion (x, y, z, w), axis) of every moving joint, so that the
    child's rotation at angle a is the origin's times a rotation by a about the axis."""
    return [(j, quaternion(_rot_rpy(*j.rpy)), j.axis) for j in tree.joints if j.kind != "fixed"]


def rotated(q0, axis, angle: float) -> tuple[float, float, float, float]:
    """q0 * (rotation by angle about the unit axis), quaternions as (x, y, z, w)."""
    h = 0.5 * angle
    s, w2 = math.sin(h), math.cos(h)
    x2, y2, z2 = axis[0] * s, axis[1] * s, axis[2] * s
    x1, y1, z1, w1 = q0
    return (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)


def link_poses(tree: RobotTree, angles: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every link's (R, t) in the root frame for the given joint angles (a joint not given: 0)."""
    poses = {ROOT: (np.eye(3), np.zeros(3))}
    for jt in tree.joints:                     # parents come before their children
        Rp, tp = poses[jt.parent]
        R, t = joint_transform(jt, angles.get(jt.name, 0.0))
        poses[jt.child] = (Rp @ R, Rp @ t + tp)
    return poses


# ---------------------------------------------------------------- URDF
def _f(*v) -> str:
    return " ".join(f"{x:.17g}" for x in v)


def build_urdf(P: DeltaParams, base_frame: str = "delta_base", platform_frame: str = "platform",
               name: str = "delta_robot") -> str:
    """URDF text of the robot (see the module docstring); joint_1..3 with config/delta.yaml's
    stops, speed and torque limits."""
    tree = robot_tree(P, base_frame, platform_frame)
    out = [f'<?xml version="1.0"?>',
           f'<!-- generated by delta_control.model.description from the robot parameters (config/delta.yaml); '
           f'{base_frame}: the paper\'s base frame (z down), {ROOT}: z up -->',
           f'<robot name="{name}">']
    for link in tree.links:
        body = []
        ine = tree.inertials.get(link)
        if ine is not None:
            body.append(f'<inertial><origin xyz="{_f(*ine.com)}" rpy="0 0 0"/><mass value="{ine.mass:.17g}"/>'
                        f'<inertia ixx="{ine.diag[0]:.17g}" ixy="0" ixz="0" iyy="{ine.diag[1]:.17g}" iyz="0" '
                        f'izz="{ine.diag[2]:.17g}"/></inertial>')
        vis = tree.visuals.get(link)
        if vis is not None:
            length, r = vis
            body.append(f'<visual><origin xyz="{_f(length / 2, 0, 0)}" rpy="{_f(0, math.pi / 2, 0)}"/>'
                        f'<geometry><cylinder length="{length:.17g}" radius="{r:.17g}"/></geometry></visual>')
        elif link == platform_frame:
            body.append(f'<visual><geometry><cylinder length="0.008" radius="{P.b + 0.01:.17g}"/></geometry></visual>')
        elif link == base_frame:
            body.append(f'<visual><origin xyz="0 0 -0.012"/><geometry><cylinder length="0.02" '
                        f'radius="{P.a + 0.03:.17g}"/></geometry></visual>')
        out.append(f'  <link name="{link}">{"".join(body)}</link>')
    for jt in tree.joints:
        s = (f'  <joint name="{jt.name}" type="{jt.kind}"><parent link="{jt.parent}"/><child link="{jt.child}"/>'
             f'<origin xyz="{_f(*jt.xyz)}" rpy="{_f(*jt.rpy)}"/>')
        if jt.kind != "fixed":
            s += f'<axis xyz="{_f(*jt.axis)}"/>'
        if jt.kind == "revolute":
            s += (f'<limit lower="{P.theta_min:.17g}" upper="{P.theta_max:.17g}" effort="{P.drive_torque_limit:.17g}" '
                  f'velocity="{P.max_velocity:.17g}"/>')
        out.append(s + "</joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"
