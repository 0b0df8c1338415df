"""The launch file and the RViz configuration, checked as far as a machine without ros2launch
allows: what they start and name exists in the package, and they are installed."""
import ast
import re
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "launch" / "delta_control.launch.py"


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and ast.unparse(n.func) == name]


def _kw(call, key):
    return next((k.value for k in call.keywords if k.arg == key), None)


def test_the_launch_file_starts_executables_the_package_installs():
    tree = ast.parse(LAUNCH.read_text())
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    setup = (REPO / "setup.py").read_text()
    entry = set(re.findall(r'"(\w+) = delta_control\.', setup))
    nodes = [c for c in _calls(tree, "Node") if ast.literal_eval(_kw(c, "package")) == "delta_control"]
    exes = {ast.literal_eval(_kw(c, "executable")) for c in nodes}
    assert exes == {"bringup", "mujoco_servo", "controller"} and exes <= entry, (exes, entry)
    bringup = next(c for c in nodes if ast.literal_eval(_kw(c, "executable")) == "bringup")
    assert _kw(bringup, "name") is None          # a name would rename both nodes of the process
    for f in re.findall(r'"(delta|servo|controller)"', ast.unparse(tree)):
        assert (REPO / "config" / f"{f}.yaml").exists(), f
    assert "DEFAULT_TOPICS" in LAUNCH.read_text()                # records what the recorder does
    assert 'glob("launch/*.launch.py")' in setup and 'glob("rviz/*.rviz")' in setup


def test_the_rviz_config_shows_what_the_controller_publishes():
    cfg = yaml.safe_load((REPO / "rviz" / "delta_control.rviz").read_text())
    vm = cfg["Visualization Manager"]
    from delta_control.shared.param_table import defaults
    from delta_control.control.controller_params import CONTROLLER_PARAMS
    assert vm["Global Options"]["Fixed Frame"] == defaults(CONTROLLER_PARAMS)["base_frame"]
    topics = [d["Topic"]["Value"] for d in vm["Displays"] if "Topic" in d]
    assert topics == ["/controller/markers"]
    assert any(d["Class"] == "rviz_default_plugins/TF" for d in vm["Displays"])


def test_the_full_install_steps_install_only_what_a_ros_install_lacks():
    """README's full-install block pip-installs requirements-base.txt: nothing ROS ships (no
    ros-jazzy-* wheels beside /opt/ros), and together with requirements-ros.txt it is the venv's
    whole requirements.txt."""
    readme = (REPO / "README.md").read_text()
    assert "pip install -r src/delta_control/requirements-base.txt" in readme
    base = [l for l in (REPO / "requirements-base.txt").read_text().splitlines() if l and not l.startswith("#")]
    assert base and not any(l.startswith(("ros-", "numpy", "PyYAML", "colcon")) for l in base), base
    req = (REPO / "requirements.txt").read_text()
    assert "-r requirements-ros.txt" in req and "-r requirements-base.txt" in req
