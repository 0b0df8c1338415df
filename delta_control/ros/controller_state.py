"""``~/controller_state`` (control_msgs/JointTrajectoryControllerState, as joint_trajectory_controller
publishes it) and ``/tf`` (tf2_msgs/TFMessage: base_frame -> platform, the platform's measured
point from the encoders; its orientation is constant), at controller_state_rate while the node is
active, stamped with sim time.  Built only where control_msgs and tf2_msgs import (make venv
builds them; a ROS install has them)."""
from __future__ import annotations


class ControllerStatePublisher:
    def __init__(self, node, loop, rate: float, child_frame: str = "platform"):
        from control_msgs.msg import JointTrajectoryControllerState
        from geometry_msgs.msg import TransformStamped
        from tf2_msgs.msg import TFMessage
        from trajectory_msgs.msg import JointTrajectoryPoint

        from . import common as ros
        self.loop, self.child = loop, child_frame
        self._State, self._Point, self._TF, self._T = JointTrajectoryControllerState, JointTrajectoryPoint, TFMessage, \
            TransformStamped
        self.state_pub = node.create_lifecycle_publisher(JointTrajectoryControllerState, "~/controller_state", 10)
        self.tf_pub = node.create_lifecycle_publisher(TFMessage, "/tf", 100)
        if rate > 0:
            ros.steady_timer(node, 1.0 / rate, self.publish)

    def publish(self) -> None:
        loop = self.loop
        fb, core = loop.fb, loop.core
        if fb is None or not loop.active:
            return
        stamp = loop.sim_time_msg()
        q, v = list(fb[0]), list(fb[1])
        qd, vd = core.last_des
        m = self._State()
        m.header.stamp = stamp
        m.joint_names = list(loop.P.joint_names)
        m.feedback = self._Point(positions=q, velocities=v)
        m.output = self._Point(effort=list(core.last_tau))
        if qd is not None:
            m.reference = self._Point(positions=list(qd), velocities=list(vd))
            m.error = self._Point(positions=[a - b for a, b in zip(qd, q)], velocities=[a - b for a, b in zip(vd, v)])
        m.speed_scaling_factor = 1.0
        self.state_pub.publish(m)
        try:
            x, y, z = loop.robot.fast.fk(*q)
        except Exception:                  # FK without a solution (a singular pose): no transform
            return
        t = self._T()
        t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, loop.shell.base_frame, self.child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
        t.transform.rotation.w = 1.0
        self.tf_pub.publish(self._TF(transforms=[t]))
