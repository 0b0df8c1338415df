<?xml version="1.0"?>
<package format="3">
  <name>composition_interfaces</name>
  <version>2.0.2</version>
  <description>The three services launch_ros imports (ros2/rcl_interfaces jazzy), for delta_control's launch tests.</description>
  <maintainer email="delta_control@example.com">delta_control developers</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>rcl_interfaces</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
