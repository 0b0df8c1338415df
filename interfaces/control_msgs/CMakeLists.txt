cmake_minimum_required(VERSION 3.16)
project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointTolerance.msg" "msg/JointComponentTolerance.msg" "msg/JointTrajectoryControllerState.msg" "action/FollowJointTrajectory.action"
  "srv/QueryTrajectoryState.srv"
  DEPENDENCIES action_msgs builtin_interfaces geometry_msgs std_msgs trajectory_msgs
)

# the PyPI wheels' include directories of their build host (drop_missing_includes.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/../drop_missing_includes.cmake)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
