"""config/moveit/ and urdf/ held to the controller: MoveIt's controller names the controller's
action and joints, its joint limits are the controller's effective ones, the SRDF's group is the
actuated joints and its passive joints the URDF's, and the installed URDF is the generator's."""
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from delta_control.control.controller_params import CONTROLLER_PARAMS
from delta_control.control.controller_settings import settings_from
from delta_control.model import description, kinematics as kin
from delta_control.model.params import DeltaParams
from delta_control.shared.param_table import expand

REPO = Path(__file__).resolve().parents[1]
MOVEIT = REPO / "config" / "moveit"
P = DeltaParams.default()


def _controller_settings():
    """The controller's settings from the shipped files (config/delta.yaml + controller.yaml)."""
    doc = yaml.safe_load((REPO / "config" / "controller.yaml").read_text())["/**/controller"]["ros__parameters"]

    def flat(m, prefix=""):
        for k, v in m.items():
            yield from flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [(f"{prefix}{k}", v)]
    values = dict(flat(doc))
    for name, prm in expand(CONTROLLER_PARAMS, P.joint_names):
        values.setdefault(name, getattr(P, prm.from_robot) if prm.from_robot else prm.default)
    return settings_from(P, values)


def test_moveit_drives_the_controllers_follow_joint_trajectory_with_its_joints():
    cfg = yaml.safe_load((MOVEIT / "moveit_controllers.yaml").read_text())
    mgr = cfg["moveit_simple_controller_manager"]
    assert mgr["controller_names"] == ["controller"]
    c = mgr["controller"]
    # the server is ~/follow_joint_trajectory of the node named controller (ros/follow_joint_trajectory.py)
    src = (REPO / "delta_control" / "ros" / "controller" / "follow_joint_trajectory.py").read_text()
    assert '"~/follow_joint_trajectory"' in src and c["action_ns"] == "follow_joint_trajectory"
    assert c["type"] == "FollowJointTrajectory" and c["joints"] == list(P.joint_names)
    w = cfg["trajectory_execution"]            # MoveIt's defaults, which README's timing section cites
    assert (w["allowed_execution_duration_scaling"], w["allowed_goal_duration_margin"]) == (1.1, 0.5)


def test_moveits_joint_limits_are_the_controllers():
    cfg, _shell, _opts = _controller_settings()
    lim = yaml.safe_load((MOVEIT / "joint_limits.yaml").read_text())["joint_limits"]
    assert list(lim) == list(P.joint_names)
    for i, j in enumerate(P.joint_names):
        assert lim[j]["has_velocity_limits"] and lim[j]["max_velocity"] == cfg.max_joint_velocity[i]
        assert lim[j]["has_acceleration_limits"] and lim[j]["max_acceleration"] == cfg.max_joint_acceleration[i]
    # positions and efforts come from the URDF
    joints = {j.get("name"): j for j in ET.fromstring(description.build_urdf(P)).iter("joint")}
    for i, j in enumerate(P.joint_names):
        L = joints[j].find("limit")
        assert float(L.get("lower")) == P.theta_min and float(L.get("upper")) == P.theta_max
        assert float(L.get("effort")) == cfg.max_joint_effort[i] and float(L.get("velocity")) == cfg.max_joint_velocity[i]


def test_the_srdf_groups_the_actuated_joints_and_names_the_passive_ones():
    srdf = ET.parse(MOVEIT / "delta_robot.srdf").getroot()
    urdf = ET.fromstring(description.build_urdf(P))
    assert srdf.get("name") == urdf.get("name")
    group = srdf.find("group[@name='delta_arm']")
    assert [j.get("name") for j in group.iter("joint")] == list(P.joint_names)
    assert [j.get("name") for j in srdf.iter("passive_joint")] == list(description.PASSIVE)
    links = {l.get("name") for l in urdf.iter("link")}
    assert srdf.find("virtual_joint").get("child_link") == "base_link" and "base_link" in links
    assert srdf.find("end_effector").get("parent_link") in links
    home = {j.get("name"): float(j.get("value")) for j in srdf.find("group_state[@name='home']").iter("joint")}
    th = kin.inverse_kinematics_legs(P, np.array([P.home])).theta1[0]
    assert np.allclose([home[j] for j in P.joint_names], th, atol=1e-4)       # robot.home


def test_the_installed_urdf_is_what_the_controller_publishes_and_the_verb_prints():
    assert (REPO / "urdf" / "delta_robot.urdf").read_text() == description.build_urdf(P), \
        "urdf/delta_robot.urdf is stale: delta-control urdf > urdf/delta_robot.urdf"
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.cli", "urdf"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout == description.build_urdf(P), r.stderr
    setup = (REPO / "setup.py").read_text()
    assert 'glob("urdf/*.urdf")' in setup and 'glob("config/moveit/*")' in setup


@pytest.mark.parametrize("bad", [["--params-file", "/nonexistent.yaml"]])
def test_the_urdf_verb_names_a_bad_parameter_file(bad):
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.cli", "urdf", *bad], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "nonexistent.yaml" in r.stderr and "Traceback" not in r.stderr
