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

from delta_control.tools.bag_recorder import DEFAULT_TOPICS     # every topic the package defines

RECORDED = sorted(DEFAULT_TOPICS)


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
        # (no name: a process-wide __node remap would rename both of its nodes)
        Node(package="delta_control", executable="bringup", output="screen",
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
