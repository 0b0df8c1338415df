"""delta_control: computed-torque control of a Delta parallel robot (Park et al., ISR 2013).

Layers, each importing only the ones above it in this list:
  model/    robot parameters, kinematics (Eqs 4-11), dynamics (Eqs 13-21), the scalar path,
            the DeltaRobot facade                                     (numpy; no ROS)
  control/  PID, trajectories, admission and the tick, deadline loops  (no ROS)
  sim/      MJCF model, AC servo drives, DeltaSim, in-process lockstep (mujoco; no ROS)
  ros/      the two nodes, wire formats, QoS and parameter helpers, message conversion, markers
  tools/    trajectory publisher, bag recorder, report, demo, validation, launcher, CLI
"""
__version__ = "0.1.0"
