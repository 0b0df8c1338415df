"""delta_control: computed-torque control of a Delta parallel robot (Park et al., ISR 2013).

Functional core (no ROS): params, kinematics, dynamics, fastpath, model, trajectory, pid,
servo_sim, control.  Imperative shell (rclpy): the *_node modules and the CLI.
"""
__version__ = "0.1.0"
