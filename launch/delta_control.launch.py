"""ros2 launch delta_control delta_control.launch.py [namespace:=robot1] [composed:=true] [autostart:=true]
    [record:=false] [bag:=DIR] [rviz:=false] [frame_prefix:=auto] [publish_tf:=true]

The simulated Delta robot under control:
  namespace:=NAME  every node and topic of this robot under /NAME (several robots on one domain:
                   launch this file once per namespace); its frames on /tf carry NAME/ (frame_prefix)
  composed:=true   servo and controller in one process (`bringup`: the servo's 5 kHz loop runs the
                   controller's update every period); false: `mujoco_servo` and `controller` as two
                   processes over delta/servo/*
  autostart:=true  both nodes configured and activated: the controller holds at the measured position
  record:=true     a rosbag2 (MCAP) of this robot's topics, by the package's bag_recorder, into bag:=DIR
                   (default delta_bag_<namespace>_<date>_<time>); an existing DIR gets a new DIR_2, DIR_3, ...
  rviz:=true       RViz with rviz/delta_control.rviz: the RobotModel from robot_description, the markers
  frame_prefix     auto: the namespace ('robot1/'); publish_tf:=false when robot_state_publisher draws it
Ctrl-C stops every node under control (the controlled stop first) and closes the bag.
"""
import datetime
import os
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = (("namespace", "", "the robot's namespace ('' = the root)"),
        ("composed", "true", "servo and controller in one process"),
        ("autostart", "true", "configure and activate both nodes"),
        ("record", "false", "record this robot's topics (bag_recorder, MCAP)"),
        ("bag", "", "the bag's directory (default delta_bag_<namespace>_<date>_<time>); never overwritten"),
        ("rviz", "false", "start RViz with the robot model"),
        ("frame_prefix", "auto", "prefix of the robot's TF frames (auto: the namespace)"),
        ("publish_tf", "true", "the controller publishes /tf (false: robot_state_publisher does)"))


def _flag(context, name: str) -> bool:
    v = LaunchConfiguration(name).perform(context).strip().lower()
    if v not in ("true", "false", "1", "0"):
        raise ValueError(f"launch argument {name}:={v!r}: expected true or false")
    return v in ("true", "1")


def free_directory(path: str) -> str:
    """path, or path_2, path_3, ... : the first that does not exist (a bag is never overwritten)."""
    if not os.path.exists(path):
        return path
    k = 2
    while os.path.exists(f"{path}_{k}"):
        k += 1
    return f"{path}_{k}"


def _rviz_config(share: str, prefix: str) -> str:
    """The packaged RViz config with this robot's frames (its frame_prefix)."""
    with open(os.path.join(share, "rviz", "delta_control.rviz")) as f:
        text = f.read()
    if not prefix:
        return os.path.join(share, "rviz", "delta_control.rviz")
    text = text.replace("Fixed Frame: base_link", f"Fixed Frame: {prefix}base_link")
    text = text.replace("TF Prefix: \"\"", f"TF Prefix: {prefix.rstrip('/')}")
    fd, path = tempfile.mkstemp(prefix="delta_control_", suffix=".rviz")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def _robot(context):
    share = get_package_share_directory("delta_control")
    cfg = {n: os.path.join(share, "config", f"{n}.yaml") for n in ("delta", "servo", "controller")}
    ns = LaunchConfiguration("namespace").perform(context).strip("/")
    prefix_arg = LaunchConfiguration("frame_prefix").perform(context)
    prefix = (f"{ns}/" if ns else "") if prefix_arg == "auto" else prefix_arg
    # node-prefixed overrides: they win over the parameter files' node sections in any namespace
    deploy = {"autostart": str(_flag(context, "autostart")).lower(), "frame_prefix": prefix_arg}

    def ros_args(*nodes, **extra):
        out = []
        for node in nodes:
            for k, v in {**deploy, **extra.get(node, {})}.items():
                out += ["-p", f"{node}:{k}:={v if v != '' else chr(39) * 2}"]
        return out
    ctrl = {"controller": {"publish_tf": str(_flag(context, "publish_tf")).lower()}}
    acts = []
    if _flag(context, "composed"):
        # (no name: a process-wide __node remap would rename both of its nodes)
        acts.append(Node(package="delta_control", executable="bringup", namespace=ns, output="screen",
                         parameters=[cfg["delta"], cfg["servo"], cfg["controller"]],
                         ros_arguments=ros_args("mujoco_servo", "controller", **ctrl)))
    else:
        acts.append(Node(package="delta_control", executable="mujoco_servo", name="mujoco_servo", namespace=ns,
                         output="screen", parameters=[cfg["delta"], cfg["servo"]],
                         ros_arguments=ros_args("mujoco_servo")))
        acts.append(Node(package="delta_control", executable="controller", name="controller", namespace=ns,
                         output="screen", parameters=[cfg["delta"], cfg["controller"]],
                         ros_arguments=ros_args("controller", **ctrl)))
    if _flag(context, "record"):
        bag = LaunchConfiguration("bag").perform(context) or \
            f"delta_bag_{ns or 'root'}_{datetime.datetime.now().strftime('%Y%m%d_%H%M%S')}"
        out = free_directory(os.path.abspath(bag))
        if out != os.path.abspath(bag):
            acts.append(LogInfo(msg=f"[delta_control] {bag} exists: recording into {out} instead"))
        acts.append(Node(package="delta_control", executable="bag_recorder", name="bag_recorder", namespace=ns,
                         output="screen", arguments=["-o", out]))
    if _flag(context, "rviz"):
        remap = [("/clock", f"/{ns}/clock")] if ns else []
        acts.append(Node(package="rviz2", executable="rviz2", name="rviz2", namespace=ns,
                         arguments=["-d", _rviz_config(share, prefix)], remappings=remap,
                         parameters=[{"use_sim_time": True}]))
    return acts


def generate_launch_description():
    return LaunchDescription([*(DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGS),
                              OpaqueFunction(function=_robot)])
