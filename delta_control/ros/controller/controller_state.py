"""``~/controller_state`` (control_msgs/JointTrajectoryControllerState, as joint_trajectory_controller
publishes it) at controller_state_rate while the node is active, stamped with sim time: the
reference, the measured feedback, their error and the output torques.  Made on the outbox's thread
from a byte template (wire.PatchTemplate).  Built only where control_msgs imports (make venv
builds it; a ROS install has it)."""
from __future__ import annotations


class ControllerState:
    def __init__(self, node, loop):
        from control_msgs.msg import JointTrajectoryControllerState
        from trajectory_msgs.msg import JointTrajectoryPoint

        from ..plumbing.wire import PatchTemplate
        self.loop = loop
        self.pub = node.create_lifecycle_publisher(JointTrajectoryControllerState, "~/controller_state", 10)
        names = list(loop.P.joint_names)

        def build(f, st):
            def point(k0, **fields):
                return JointTrajectoryPoint(**{name: [f(k0 + 3 * i + j) for j in range(3)]
                                               for i, name in enumerate(fields)})
            m = JointTrajectoryControllerState(joint_names=names)
            m.header.stamp = st(0)
            m.reference = point(0, positions=1, velocities=1, accelerations=1)
            m.feedback = point(9, positions=1, velocities=1)
            m.error = point(15, positions=1, velocities=1)
            m.output = point(21, effort=1)
            m.speed_scaling_factor = 1.0
            return m
        self.template = PatchTemplate(build)

    def encode(self, s) -> list:
        """(the outbox's thread) [(publisher, bytes)] for a tick's values (state_topics.TopicValues):
        reference (with its accelerations), feedback, error (the drives report no acceleration:
        feedback and error carry none, as JTC's without an acceleration state interface), output
        torques."""
        q, v = s.q, s.v
        qd, vd = s.q_des, s.v_des
        if qd is None:
            qd, vd = q, v
        err = [a - b for a, b in zip(qd, q)] + [a - b for a, b in zip(vd, v)]
        a = s.a_des
        return [(self.pub, self.template.encode(s.sec, s.nanosec, (*qd, *vd, a[0], a[1], a[2], *q, *v, *err,
                                                                   *s.tau)))]
