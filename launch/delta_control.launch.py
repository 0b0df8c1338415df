"""ros2 launch delta_control delta_control.launch.py [composed:=true] [record:=false] [rviz:=false]
[autostart:=true] [bag:=delta_run]

The simulated Delta robot under control, for a full ROS 2 Jazzy install:
  composed:=true   servo and controller in one process (`bringup`: the servo's 5 kHz loop runs the
                   controller's update every period); false: `mujoco_servo` and `controller` as two
                   processes over /delta/servo/*
  autostart:=true  both nodes configured and activated (the controller holds at the measured position)
  record:=true     `ros2 bag record` of the package's topics into bag:=DIR (MCAP)
  rviz:=true       RViz with rviz/delta_control.rviz (the robot as markers, the platform on /tf)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# what the package publishes (README "Using it with a full ROS 2 Jazzy install")
RECORDED = ["/delta/servo/samples", "/delta/servo/joint_feedback", "/delta/servo/effort_command",
            "/delta/servo/drive_state", "/delta/servo/platform_position", "/joint_states", "/controller/reference",
            "/controller/platform", "/controller/platform_desired", "/controller/tracking_error",
            "/controller/status", "/controller/state", "/controller/controller_state", "/controller/cartesian_trajectory",
            "/controller/joint_trajectory", "/controller/goal", "/tf", "/diagnostics"]


def generate_launch_description():
    share = get_package_share_directory("delta_control")
    cfg = {n: os.path.join(share, "config", f"{n}.yaml") for n in ("delta", "servo", "controller")}
    composed, autostart = LaunchConfiguration("composed"), LaunchConfiguration("autostart")
    auto = {"autostart": autostart}
    return LaunchDescription([
        DeclareLaunchArgument("composed", default_value="true", description="servo and controller in one process"),
        DeclareLaunchArgument("autostart", default_value="true", description="configure and activate both nodes"),
        DeclareLaunchArgument("record", default_value="false", description="record the package's topics"),
        DeclareLaunchArgument("bag", default_value="delta_run", description="the bag's directory"),
        DeclareLaunchArgument("rviz", default_value="false", description="start RViz"),
        Node(package="delta_control", executable="bringup", name="bringup", output="screen",
             parameters=[cfg["delta"], cfg["servo"], cfg["controller"], auto], condition=IfCondition(composed)),
        Node(package="delta_control", executable="mujoco_servo", name="mujoco_servo", output="screen",
             parameters=[cfg["delta"], cfg["servo"], auto], condition=UnlessCondition(composed)),
        Node(package="delta_control", executable="controller", name="controller", output="screen",
             parameters=[cfg["delta"], cfg["controller"], auto], condition=UnlessCondition(composed)),
        ExecuteProcess(cmd=["ros2", "bag", "record", "-s", "mcap", "-o", LaunchConfiguration("bag"), *RECORDED],
                       output="screen", condition=IfCondition(LaunchConfiguration("record"))),
        Node(package="rviz2", executable="rviz2", name="rviz2",
             arguments=["-d", os.path.join(share, "rviz", "delta_control.rviz")],
             condition=IfCondition(LaunchConfiguration("rviz"))),
    ])
