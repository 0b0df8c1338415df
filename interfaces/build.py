"""Build the message packages delta_control needs that PyPI does not have, into this venv.

    python interfaces/build.py        (make venv runs it)

control_msgs (the subset in interfaces/control_msgs: FollowJointTrajectory, JointTolerance,
JointComponentTolerance, JointTrajectoryControllerState, the jazzy-branch layout) and tf2_msgs
(TFMessage) are generated with the rosidl wheels from PyPI (pinned in
interfaces/requirements.txt) and installed into the venv's prefix, where the ROS wheels'
bootstrapper finds them.  A package that already imports (a full ROS install, or built before)
is used as it is and nothing is built.  A missing toolchain piece is one line and exit code 3.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# each package and the import that shows it is complete (a control_msgs without QueryTrajectoryState is rebuilt)
PACKAGES = {"control_msgs": "from control_msgs.srv import QueryTrajectoryState; import control_msgs.action",
            "tf2_msgs": "import tf2_msgs.msg"}


def _imports(probe: str) -> bool:
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True)
    return r.returncode == 0


def _say(msg: str) -> None:
    print(f"[interfaces] {msg}", flush=True)


def build_wheels_ready(todo) -> bool:
    """The toolchain and the rosidl build wheels (interfaces/requirements.txt) are there."""
    missing = [t for t in ("cmake", "make", "cc", "c++") if shutil.which(t) is None]
    if missing:
        _say(f"cannot build {', '.join(todo)}: {', '.join(missing)} not found (install cmake and a C/C++ "
             "compiler, e.g. apt install cmake build-essential)")
        return False
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "-r", str(HERE / "requirements.txt")])
    if r.returncode:
        _say("cannot build: installing the rosidl build wheels (interfaces/requirements.txt) failed")
        return False
    return True


def build_package(pkg: str, source: Path, probe: str) -> bool:
    """Generate, build and install one interface package from `source` into the venv's prefix;
    True when the probe (`import ...`) works afterwards (else one line saying why)."""
    prefix = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), MAKEFLAGS="-j1")
    env["PATH"] = f"{prefix / 'bin'}:{env.get('PATH', '')}"
    b = prefix / "build-interfaces" / pkg
    _say(f"{pkg}: generating and building into {prefix} ...")
    steps = [["cmake", "-S", str(source), "-B", str(b), f"-DCMAKE_INSTALL_PREFIX={prefix}",
              f"-DCMAKE_PREFIX_PATH={prefix}", f"-DPython3_EXECUTABLE={sys.executable}",
              f"-DDELTA_INTERFACES_DIR={HERE}", "-DBUILD_TESTING=OFF", "-DCMAKE_BUILD_TYPE=Release"],
             ["cmake", "--build", str(b)], ["cmake", "--install", str(b)]]
    for cmd in steps:
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode:
            tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
            _say(f"{pkg}: `{' '.join(cmd[:2])}` failed:\n{tail}")
            return False
    shutil.rmtree(b, ignore_errors=True)
    if not _imports(probe):
        _say(f"{pkg}: built and installed, but `{probe}` still fails")
        return False
    _say(f"{pkg}: built")
    return True


def main() -> int:
    todo = [p for p, mod in PACKAGES.items() if not _imports(mod)]
    for p in PACKAGES:
        if p not in todo:
            _say(f"{p}: imports already; using it (nothing built)")
    if not todo:
        return 0
    if not build_wheels_ready(todo):
        return 3
    for pkg in todo:
        if not build_package(pkg, HERE / pkg, PACKAGES[pkg]):
            return 3
    shutil.rmtree(Path(sys.prefix) / "build-interfaces", ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
