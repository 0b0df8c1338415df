"""ament_python package: `colcon build` installs the executables into lib/delta_control so that
`ros2 run delta_control <exe>` finds them, and the config, launch and RViz files into
share/delta_control/."""
from glob import glob

from setuptools import find_packages, setup

package_name = "delta_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/moveit", glob("config/moveit/*")),
        ("share/" + package_name + "/urdf", glob("urdf/*.urdf")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="delta_control developers",
    maintainer_email="delta_control@example.com",
    description="Computed-torque control of a Delta parallel robot with a MuJoCo servo simulation",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "delta-control = delta_control.tools.cli:main",
            "mujoco_servo = delta_control.ros.plumbing.entry:mujoco_servo",
            "controller = delta_control.ros.plumbing.entry:controller",
            "bringup = delta_control.ros.plumbing.entry:bringup",
            "trajectory_publisher = delta_control.tools.trajectory_publisher:main",
            "bag_recorder = delta_control.tools.bag_recorder:main",
        ],
    },
)
