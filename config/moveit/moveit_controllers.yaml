# MoveIt's controller manager for delta_control (moveit_simple_controller_manager): the
# controller's ~/follow_joint_trajectory, served as joint_trajectory_controller serves it.
# Under a namespace (launch namespace:=robot1) run move_group in it too, or name the action
# robot1/controller.  Held to the controller's names by test/test_moveit_config.py.
moveit_controller_manager: moveit_simple_controller_manager/MoveItSimpleControllerManager
moveit_simple_controller_manager:
  controller_names:
    - controller
  controller:
    type: FollowJointTrajectory
    action_ns: follow_joint_trajectory
    default: true
    joints:
      - joint_1
      - joint_2
      - joint_3
# MoveIt's execution window (its defaults): a goal is cancelled after
# allowed_execution_duration_scaling x duration + allowed_goal_duration_margin (s)
trajectory_execution:
  allowed_execution_duration_scaling: 1.1
  allowed_goal_duration_margin: 0.5
  allowed_start_tolerance: 0.01
