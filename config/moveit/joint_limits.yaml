# MoveIt's joint limits for the planning group delta_arm: config/delta.yaml's robot limits (the
# controller's joint_limits may only tighten them).  Held to the controller's effective limits by
# test/test_moveit_config.py.  Positions come from the URDF (robot.theta_min / theta_max).
default_velocity_scaling_factor: 0.1
default_acceleration_scaling_factor: 0.1
joint_limits:
  joint_1:
    has_velocity_limits: true
    max_velocity: 50.0
    has_acceleration_limits: true
    max_acceleration: 2000.0
  joint_2:
    has_velocity_limits: true
    max_velocity: 50.0
    has_acceleration_limits: true
    max_acceleration: 2000.0
  joint_3:
    has_velocity_limits: true
    max_velocity: 50.0
    has_acceleration_limits: true
    max_acceleration: 2000.0
