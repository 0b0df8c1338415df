import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def rig(tmp_path):
    from rosutil import RosRig
    r = RosRig(tmp_path)
    yield r
    r.close()


@pytest.fixture(scope="session")
def workspace(tmp_path_factory):
    """The package as a user installs it: `colcon build` into a workspace (once per session); its
    install space (share/, lib/delta_control/ executables, site-packages) for ros2 run / launch."""
    ws = tmp_path_factory.mktemp("ws")
    colcon = Path(sys.executable).parent / "colcon"
    r = subprocess.run([str(colcon), "--log-base", str(ws / "log"), "build", "--base-paths", str(REPO),
                        "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
                       capture_output=True, text=True, timeout=300, cwd=ws)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return ws / "install"
