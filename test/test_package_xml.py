"""package.xml declares what the package needs: every ROS package its code and launch file
import, and the Python packages with rosdep keys; what rosdep cannot install is in
requirements-base.txt (README's full-install step)."""
import ast
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STDLIB_OR_OWN = {"__future__", "delta_control"}
PYTHON_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
               "mujoco": "python3-mujoco-pip", "rosbags": "python3-rosbags-pip",
               "numba": "python3-numba", "llvmlite": "python3-llvmlite"}
PIP_ONLY = {"ruckig", "mcap", "mcap_ros2"}          # no rosdep key: requirements-base.txt


def _imports(paths):
    out = set()
    for p in paths:
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.Import):
                out |= {a.name.split(".")[0] for a in n.names}
            elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                out.add(n.module.split(".")[0])
    return out


def test_every_imported_ros_and_python_package_is_declared():
    import sys
    deps = {e.text for e in ET.parse(REPO / "package.xml").getroot() if e.tag.endswith("depend")}
    files = [*(REPO / "delta_control").rglob("*.py"), *(REPO / "launch").glob("*.py")]
    third = _imports(files) - STDLIB_OR_OWN - set(sys.stdlib_module_names)
    for mod in sorted(third):
        if mod in PIP_ONLY:
            base = (REPO / "requirements-base.txt").read_text()
            assert mod.replace("_", "-").split("-")[0] in base, f"{mod}: not in requirements-base.txt"
            continue
        key = PYTHON_KEYS.get(mod, mod)
        assert key in deps, f"package.xml does not declare {key} (imported as {mod})"
    # the launch file starts rviz2; the interfaces built for pip-only venvs are declared as the real packages
    assert {"rviz2", "control_msgs", "tf2_msgs", "launch", "launch_ros", "lifecycle_msgs"} <= deps
