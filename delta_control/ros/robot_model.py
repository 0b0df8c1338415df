"""The robot model for RViz, MoveIt and robot_state_publisher (model/description.py):

  robot_description  std_msgs/String, latched: the URDF, generated from the robot parameters
  /tf_static         the URDF's fixed joints (base_link -> base_frame, the platform's mount), latched
  /tf                every moving joint of the URDF, from the measured arm angles (the passive
                     ones from the kinematics), at controller_state_rate, sim time
  joint_states       every joint of the URDF (actuated: measured; passive: from the kinematics),
                     at controller_state_rate: what robot_state_publisher needs to draw the
                     forearms (the actuated joints alone also go out at state_publish_rate)

Frames carry the controller's frame_prefix ('robot1/delta_base').  /tf needs tf2_msgs; the
rest does not.  A user who runs robot_state_publisher instead sets publish_tf false.
"""
from __future__ import annotations

from ..model import description


class RobotModelPublisher:
    def __init__(self, node, loop, rate: float, tf: bool):
        """tf: publish /tf and /tf_static (tf2_msgs imports and publish_tf is set)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from . import common as ros
        from . import names
        self.loop = loop
        shell, P = loop.shell, loop.P
        self.tree = description.robot_tree(P, shell.base_frame, shell.platform_joint)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.urdf = description.build_urdf(P, shell.base_frame, shell.platform_joint)
        self.desc_pub = node.create_publisher(String, names.ROBOT_DESCRIPTION, latched)
        self.desc_pub.publish(String(data=self.urdf))
        self._JointState = JointState
        self.js_pub = node.create_lifecycle_publisher(JointState, names.JOINT_STATES, ros.STATE)
        self.names = [*P.joint_names, *description.PASSIVE]
        prefix = loop.frame_prefix
        index = {n: k for k, n in enumerate(self.names)}
        self._moving = [(index[j.name], prefix + j.parent, prefix + j.child, j.xyz, q0, axis)
                        for j, q0, axis in description.moving_joint_rotations(self.tree)]
        self.tf_pub = None
        if tf:
            from tf2_msgs.msg import TFMessage
            self._TF = TFMessage
            self.tf_pub = node.create_lifecycle_publisher(TFMessage, names.TF, 100)
            static = node.create_publisher(TFMessage, names.TF_STATIC, latched)
            fixed = [(prefix + j.parent, prefix + j.child, j.xyz, description.quaternion(description.joint_transform(j)[0]))
                     for j in self.tree.joints if j.kind == "fixed"]
            static.publish(TFMessage(transforms=[self._transform(*f) for f in fixed]))
            self._static_pub = static            # kept: the latched sample lives with its publisher
        if rate > 0:
            ros.steady_timer(node, 1.0 / rate, self.publish)

    @staticmethod
    def _transform(parent, child, t, q, stamp=None):
        from geometry_msgs.msg import TransformStamped
        m = TransformStamped()
        if stamp is not None:
            m.header.stamp = stamp
        m.header.frame_id, m.child_frame_id = parent, child
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = (float(x) for x in t)
        m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z, m.transform.rotation.w = q
        return m

    def joint_state(self):
        """(positions, velocities) of every joint (self.names) now, or None (no feedback, a pose
        without a solution)."""
        fb = self.loop.fb
        if fb is None:
            return None
        q, v = tuple(fb[0]), tuple(fb[1])
        passive = description.passive_joints(self.loop.robot.fast, q, v)
        if passive is None:
            return None
        return list(q + passive[0]), list(v + passive[1])

    def publish(self) -> None:
        loop = self.loop
        if not loop.active:
            return
        s = self.joint_state()
        if s is None:
            return
        pos, vel = s
        stamp = loop.sim_time_msg()
        m = self._JointState(name=self.names, position=pos, velocity=vel)
        m.header.stamp = stamp
        self.js_pub.publish(m)
        if self.tf_pub is not None:
            rotated, tf = description.rotated, self._transform
            self.tf_pub.publish(self._TF(transforms=[tf(parent, child, t, rotated(q0, axis, pos[k]), stamp)
                                                     for k, parent, child, t, q0, axis in self._moving]))
