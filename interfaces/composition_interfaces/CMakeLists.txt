# composition_interfaces (ros2/rcl_interfaces, jazzy 2.0.2) for the launch tests only: launch_ros
# imports it at start.  The .srv files come from ../shared/vendor's tarball (interfaces/vendor_launch.py
# copies them into srv/ before the build); built like control_msgs, from the PyPI rosidl wheels.
cmake_minimum_required(VERSION 3.16)
project(composition_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(rcl_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/LoadNode.srv" "srv/ListNodes.srv" "srv/UnloadNode.srv"
  DEPENDENCIES rcl_interfaces
)

include(${DELTA_INTERFACES_DIR}/drop_missing_includes.cmake)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
