"""The robot model for RViz, MoveIt and robot_state_publisher (model/description.py):

  robot_description  std_msgs/String, latched: the URDF, generated from the robot parameters
  /tf_static         the URDF's fixed joints (base_link -> base_frame, the platform's mount), latched
  /tf                every moving joint of the URDF, from the measured arm angles (the passive
                     ones from the kinematics), at controller_state_rate, sim time
  joint_states       every joint of the URDF (actuated: measured; passive: from the kinematics),
                     at controller_state_rate: what robot_state_publisher needs to draw the
                     forearms (the actuated joints alone also go out at state_publish_rate)

Frames carry the controller's frame_prefix ('robot1/delta_base').  The two latched ones go out
once, at configure; the two at controller_state_rate are made on the outbox's thread from byte
templates (wire.PatchTemplate: rclpy takes ~0.9 ms to serialize an 11-transform TFMessage) and
leave through the loop's output (the outbox in process).  /tf needs tf2_msgs; the rest does not.
A user who runs robot_state_publisher instead sets publish_tf false.
"""
from __future__ import annotations

from ...model import description


class RobotModel:
    def __init__(self, node, loop, prefix: str, tf: bool):
        """prefix: the frame prefix; tf: publish /tf and /tf_static (tf2_msgs imports and
        publish_tf is set)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from ..plumbing import qos
        from ..plumbing import names
        from ..plumbing.wire import PatchTemplate
        self.loop = loop
        shell, P = loop.shell, loop.P
        tree = description.robot_tree(P, shell.base_frame, shell.platform_joint)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.urdf = description.build_urdf(P, shell.base_frame, shell.platform_joint)
        self.desc_pub = node.create_publisher(String, names.ROBOT_DESCRIPTION, latched)
        self.desc_pub.publish(String(data=self.urdf))
        self.names = [*P.joint_names, *description.PASSIVE]
        n = len(self.names)
        self.js_pub = node.create_lifecycle_publisher(JointState, names.JOINT_STATES, qos.STATE)

        def joint_state(f, st):
            # (effort too: a JointState ending in an empty array serializes with 4 bytes that
            # rosbags' reader refuses as a size mismatch)
            m = JointState(name=self.names, position=[f(k) for k in range(n)],
                           velocity=[f(n + k) for k in range(n)], effort=[f(2 * n + k) for k in range(n)])
            m.header.stamp = st(0)
            return m
        self.js = PatchTemplate(joint_state)
        index = {j: k for k, j in enumerate(self.names)}
        self._moving = [(index[j.name], q0, axis) for j, q0, axis in description.moving_joint_rotations(tree)]
        self.tf_pub = self.tf = None
        if tf:
            from geometry_msgs.msg import TransformStamped
            from tf2_msgs.msg import TFMessage

            def transform(parent, child, t, q, stamp=None):
                m = TransformStamped()
                if stamp is not None:
                    m.header.stamp = stamp
                m.header.frame_id, m.child_frame_id = prefix + parent, prefix + child
                tr, r = m.transform.translation, m.transform.rotation
                tr.x, tr.y, tr.z = (float(x) for x in t)
                r.x, r.y, r.z, r.w = q
                return m
            static = node.create_publisher(TFMessage, names.TF_STATIC, latched)
            static.publish(TFMessage(transforms=[
                transform(j.parent, j.child, j.xyz, description.quaternion(description.joint_transform(j)[0]))
                for j in tree.joints if j.kind == "fixed"]))
            self._static_pub = static            # kept: the latched sample lives with its publisher
            self.tf_pub = node.create_lifecycle_publisher(TFMessage, names.TF, 100)
            moving = [j for j in tree.joints if j.kind != "fixed"]     # translations fixed: pure rotations
            self.tf = PatchTemplate(lambda f, st: TFMessage(transforms=[
                transform(j.parent, j.child, j.xyz, (f(4 * k), f(4 * k + 1), f(4 * k + 2), f(4 * k + 3)), st(0))
                for k, j in enumerate(moving)]))

    def encode(self, s) -> list:
        """(the outbox's thread) [(publisher, bytes)] of every joint's state and /tf for a tick's
        values (state_topics.TopicValues: the measured arm angles and rates); [] where the pose
        has no solution."""
        q, v = s.q, s.v
        passive = description.passive_joints(s.robot.fast, tuple(q), tuple(v))
        if passive is None:
            return []
        pos = (*q, *passive[0])
        effort = (*s.tau, *(0.0,) * len(passive[0]))       # the passive joints carry none
        out = [(self.js_pub, self.js.encode(s.sec, s.nanosec, (*pos, *v, *passive[1], *effort)))]
        if self.tf is not None:
            rotated, quats = description.rotated, []
            for k, q0, axis in self._moving:
                quats.extend(rotated(q0, axis, pos[k]))
            out.append((self.tf_pub, self.tf.encode(s.sec, s.nanosec, quats)))
        return out
