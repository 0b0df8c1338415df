"""Conversions between numpy trajectories and ROS trajectory messages (no node needed)."""
from __future__ import annotations

import numpy as np


def _duration(t: float):
    from builtin_interfaces.msg import Duration
    ns = int(round(t * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def cartesian_trajectory_msg(t, p, v=None, a=None, frame_id: str = "delta_base", joint: str = "platform"):
    """trajectory_msgs/MultiDOFJointTrajectory with one joint (the platform point): p, v, a in m, m/s, m/s^2."""
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = frame_id
    msg.joint_names = [joint]
    p = np.asarray(p, float)
    for k in range(len(t)):
        pt = MultiDOFJointTrajectoryPoint()
        tr = Transform()
        tr.translation.x, tr.translation.y, tr.translation.z = (float(x) for x in p[k])
        tr.rotation.w = 1.0
        pt.transforms = [tr]
        if v is not None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in v[k])
            pt.velocities = [tw]
        if a is not None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.linear.z = (float(x) for x in a[k])
            pt.accelerations = [tw]
        pt.time_from_start = _duration(float(t[k]))
        msg.points.append(pt)
    return msg


def joint_trajectory_msg(t, q, qd=None, qdd=None, names=("joint_1", "joint_2", "joint_3")):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.joint_names = list(names)
    for k in range(len(t)):
        pt = JointTrajectoryPoint()
        pt.positions = [float(x) for x in q[k]]
        if qd is not None:
            pt.velocities = [float(x) for x in qd[k]]
        if qdd is not None:
            pt.accelerations = [float(x) for x in qdd[k]]
        pt.time_from_start = _duration(float(t[k]))
        msg.points.append(pt)
    return msg


def controller_state(m) -> dict[str, str]:
    """A controller ``~/state`` message (diagnostic_msgs/DiagnosticStatus) as a dict: ``state``,
    ``reason``, ``event`` (transition | rejected | superseded | notice), ``sim_time_s`` and counters."""
    return {kv.key: kv.value for kv in m.values}
