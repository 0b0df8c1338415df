"""``~/controller_state`` (control_msgs/JointTrajectoryControllerState, as joint_trajectory_controller
publishes it) at controller_state_rate while the node is active, stamped with sim time.  Built
only where control_msgs imports (make venv builds it; a ROS install has it)."""
from __future__ import annotations


class ControllerStatePublisher:
    def __init__(self, node, loop, rate: float):
        from control_msgs.msg import JointTrajectoryControllerState
        from trajectory_msgs.msg import JointTrajectoryPoint

        from . import common as ros
        self.loop = loop
        self._State, self._Point = JointTrajectoryControllerState, JointTrajectoryPoint
        self.state_pub = node.create_lifecycle_publisher(JointTrajectoryControllerState, "~/controller_state", 10)
        if rate > 0:
            ros.steady_timer(node, 1.0 / rate, self.publish)

    def publish(self) -> None:
        loop = self.loop
        fb, core = loop.fb, loop.core
        if fb is None or not loop.active:
            return
        q, v = list(fb[0]), list(fb[1])
        qd, vd = core.last_des
        m = self._State()
        m.header.stamp = loop.sim_time_msg()
        m.joint_names = list(loop.P.joint_names)
        m.feedback = self._Point(positions=q, velocities=v)
        m.output = self._Point(effort=list(core.last_tau))
        if qd is not None:
            m.reference = self._Point(positions=list(qd), velocities=list(vd))
            m.error = self._Point(positions=[a - b for a, b in zip(qd, q)], velocities=[a - b for a, b in zip(vd, v)])
        m.speed_scaling_factor = 1.0
        self.state_pub.publish(m)
