"""For the launch tests: the real ROS 2 launch (3.4.3) and launch_ros (0.26.6, jazzy) in this venv,
from the vendored upstream sources, where ``import launch_ros`` fails (a full ROS install has them).

    python interfaces/vendor_launch.py         (make test runs it once)

The sources are ``ros2-launch-jazzy.tar.gz`` in $DELTA_VENDOR_DIR, else ../shared/vendor beside the
repository.  launch and launch_ros install with pip; composition_interfaces (three .srv files
launch_ros imports) builds like control_msgs (interfaces/build.py).  Nothing of the package itself
needs them: without the tarball this says so in one line, exits 0, and the launch tests skip,
saying why.  Exit 3 when the tarball is there but the install fails.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from build import _imports, _say, build_package, build_wheels_ready  # noqa: E402

TARBALL = "ros2-launch-jazzy.tar.gz"
PIP = ("osrf-pycommon==2.0.2",)        # launch's one dependency not in the venv (lark: the rosidl wheels')


def vendor_dir() -> Path:
    return Path(os.environ.get("DELTA_VENDOR_DIR") or HERE.parent.parent / "shared" / "vendor")


def main() -> int:
    if _imports("import launch_ros.actions"):
        _say("launch_ros imports already; using it (nothing installed)")
        return 0
    tar = vendor_dir() / TARBALL
    if not tar.is_file():
        _say(f"no {tar}: the launch tests will skip (set DELTA_VENDOR_DIR to the folder that holds {TARBALL})")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        with tarfile.open(tar) as t:
            t.extractall(tmp, filter="data")
        src = {p.name.rsplit("-", 1)[0]: p for p in Path(tmp).iterdir() if p.is_dir()}
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", *PIP,
                            str(src["launch"]), str(src["launch_ros"])], capture_output=True, text=True)
        if r.returncode:
            tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-10:])
            _say(f"installing launch / launch_ros from the vendored sources failed:\n{tail}")
            return 3
        if not _imports("import composition_interfaces.srv"):
            if not build_wheels_ready(["composition_interfaces"]):
                return 3
            pkg = Path(tmp) / "composition_interfaces_build"
            shutil.copytree(HERE / "composition_interfaces", pkg)
            shutil.copytree(src["composition_interfaces"] / "srv", pkg / "srv")
            if not build_package("composition_interfaces", pkg, "import composition_interfaces.srv"):
                return 3
            shutil.rmtree(Path(sys.prefix) / "build-interfaces", ignore_errors=True)
    if not _imports("import launch_ros.actions"):
        _say("launch_ros installed, but `import launch_ros.actions` fails")
        return 3
    _say("launch 3.4.3 and launch_ros 0.26.6 installed from the vendored sources (for the launch tests)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
