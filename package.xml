<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>delta_control</name>
  <version>0.1.0</version>
  <description>Computed-torque control of a Delta parallel robot (Park et al., ISR 2013): a 5 kHz PID
    loop with 1 kHz inverse-dynamics feedforward, and a MuJoCo simulation standing in for the AC servo drives.</description>
  <maintainer email="delta_control@example.com">delta_control developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <!-- ROS 2 (rosdep keys: the package names); test/test_package_xml.py holds this list to the imports -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>        <!-- ~/follow_joint_trajectory, ~/controller_state (optional at run time) -->
  <exec_depend>tf2_msgs</exec_depend>            <!-- /tf, /tf_static (optional at run time) -->
  <exec_depend>launch</exec_depend>              <!-- launch/delta_control.launch.py -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rviz2</exec_depend>               <!-- rviz:=true -->
  <!-- Python (rosdep keys in rosdistro's rosdep/base.yaml and python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-numba</exec_depend>          <!-- the compiled model (optional at run time) -->
  <exec_depend>python3-llvmlite</exec_depend>       <!-- numba's code generator: the steady period's call of libmujoco's mj_step -->
  <!-- no rosdep key has ruckig's Python module (the key ruckig is the C++ library) nor mcap's reader:
       pip install -r requirements-base.txt installs them, pinned (README, "a full ROS 2 Jazzy install") -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
