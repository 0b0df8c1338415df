"""What `ros2 launch PACKAGE FILE name:=value ...` runs (ros2launch's launch_a_launch_file), for
machines without ros2cli: a LaunchService that includes the installed launch file with the
arguments.  Its SIGINT handling is launch's own (it asks every process to stop, then escalates).

    python test/run_launch.py delta_control delta_control.launch.py namespace:=robot1 ...
"""
import os
import sys

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def main(argv) -> int:
    package, file, *rest = argv
    path = os.path.join(get_package_share_directory(package), "launch", file)
    args = [tuple(a.split(":=", 1)) for a in rest]
    ls = LaunchService(argv=rest, noninteractive=True)
    ls.include_launch_description(LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(path), launch_arguments=args)]))
    return ls.run()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
