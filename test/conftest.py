import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Ctrl-C as a terminal gives it: a shell's background job starts with SIGINT ignored, and every
# process started from it (launch among them) would inherit that and never hear a test's SIGINT.
# A handled signal is back to its default in a child after exec.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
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
