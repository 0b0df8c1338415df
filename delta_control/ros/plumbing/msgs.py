"""Conversions between numpy arrays and ROS messages, both ways, in one place (no node needed).
A message that cannot be converted raises TrajectoryRejected saying why."""
from __future__ import annotations

import numpy as np


def sec_nsec(t: float) -> tuple[int, int]:
    """A time in seconds (sim time: every stamp's clock) as ROS's (sec, nanosec), to the ns."""
    return divmod(int(round(t * 1e9)), 1_000_000_000)


def _duration(t: float):
    from builtin_interfaces.msg import Duration
    sec, nsec = sec_nsec(t)
    return Duration(sec=sec, nanosec=nsec)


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
    ``reason``, ``event`` (transition | rejected | superseded | notice), ``sim_time_s``, ``result``
    (the last trajectory's: SUCCESSFUL | PATH_TOLERANCE_VIOLATED | GOAL_TOLERANCE_VIOLATED, empty
    while one runs) and counters."""
    return {kv.key: kv.value for kv in m.values}


def _seconds(d) -> float:
    return d.sec + d.nanosec * 1e-9


def cartesian_trajectory_arrays(msg):
    """MultiDOFJointTrajectory (one joint, the platform) -> (t s, p m, v m/s or None, a m/s^2 or None)."""
    from ...control.admission import TrajectoryRejected
    pts = msg.points
    t = np.array([_seconds(pt.time_from_start) for pt in pts])
    if any(len(pt.transforms) != 1 for pt in pts):
        raise TrajectoryRejected("every point needs exactly one transform (the platform)")
    p = np.array([[pt.transforms[0].translation.x, pt.transforms[0].translation.y,
                   pt.transforms[0].translation.z] for pt in pts]).reshape(-1, 3)
    nv = {len(pt.velocities) for pt in pts}
    na = {len(pt.accelerations) for pt in pts}
    if not nv <= {0, 1} or len(nv) > 1 or not na <= {0, 1} or len(na) > 1:
        raise TrajectoryRejected("velocities/accelerations must be given for every point or for none")
    v = np.array([[pt.velocities[0].linear.x, pt.velocities[0].linear.y, pt.velocities[0].linear.z]
                  for pt in pts]) if nv == {1} else None
    a = np.array([[pt.accelerations[0].linear.x, pt.accelerations[0].linear.y,
                   pt.accelerations[0].linear.z] for pt in pts]) if na == {1} else None
    return t, p, v, a


def joint_trajectory_arrays(msg, joint_names):
    """JointTrajectory (joints in any order) -> (t s, q rad, qd rad/s or None, qdd rad/s^2 or None),
    columns in `joint_names` order."""
    from ...control.admission import TrajectoryRejected
    names = list(msg.joint_names)
    if sorted(names) != sorted(joint_names):
        raise TrajectoryRejected(f"joint_names {names} must be {list(joint_names)} (any order)")
    order = [names.index(n) for n in joint_names]
    pts = msg.points
    t = np.array([_seconds(pt.time_from_start) for pt in pts])

    def col(field):
        lens = {len(getattr(pt, field)) for pt in pts}
        if lens == {0}:
            return None
        if lens != {3}:
            raise TrajectoryRejected(f"{field}: every point needs 3 values (or none), got lengths {sorted(lens)}")
        return np.array([[getattr(pt, field)[i] for i in order] for pt in pts])
    q = col("positions")
    if q is None:
        raise TrajectoryRejected("positions missing")
    if any(len(pt.effort) for pt in pts):       # as joint_trajectory_controller: the torque is the controller's
        raise TrajectoryRejected("Trajectories with effort fields are currently not supported.")
    return t, q, col("velocities"), col("accelerations")
