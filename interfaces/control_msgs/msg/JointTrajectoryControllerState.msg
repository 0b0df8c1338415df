# control_msgs (jazzy branch, 5.x) JointTrajectoryControllerState: the state of a joint trajectory
# controller; the header stamp is the controller's update time.
std_msgs/Header header

string[] joint_names
# The set point, that is, desired state.
trajectory_msgs/JointTrajectoryPoint reference
# Current value of the process (the latest measurement).
trajectory_msgs/JointTrajectoryPoint feedback
# The error of the controlled value: reference - feedback.
trajectory_msgs/JointTrajectoryPoint error
# Current output of the controller.
trajectory_msgs/JointTrajectoryPoint output

string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output

# The scaling factor applied to the trajectory's time (1.0: as planned).
float64 speed_scaling_factor
