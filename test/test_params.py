"""The parameter file: one source of truth, validated with messages that name the key."""
import re
import textwrap

import pytest
import yaml

from delta_control.model.params import DeltaParams, ParameterError, default_config_path


def write(tmp_path, robot: dict):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"robot": robot}}}))
    return f


def base():
    return yaml.safe_load(default_config_path().read_text())["/**"]["ros__parameters"]["robot"]


def test_default_file_holds_the_papers_tables():
    P = DeltaParams.default()
    assert (P.a, P.b, P.l1, P.l2) == (0.100, 0.0225, 0.171, 0.396)
    assert (P.m1, P.m2, P.m_platform, P.payload) == (0.426, 0.069, 0.096, 0.5)
    assert P.l1c == 0.06184 and P.I1 == 39.8e-4
    assert P.gear_ratio ** 2 * P.motor_inertia == pytest.approx(25 ** 2 * 0.24e-4)
    assert P.gravity == 9.81


@pytest.mark.parametrize("key,value,match", [
    ("l1", -0.171, "robot.l1: must be > 0"),
    ("m1", "heavy", "robot.m1: expected a number"),
    ("I1", "1e-4", "1.0e-4"),
    ("l2", 0.05, "robot.l2"),
    ("I1", 0.0001, "parallel-axis"),
    ("theta_max", -1.0, "theta_min < theta_max"),
    ("joint_names", ["a", "a", "b"], "joint_names"),
    ("home", [0.0, 0.0, 0.9], "robot.home"),
])
def test_bad_values_are_named(tmp_path, key, value, match):
    r = base()
    r[key] = value
    with pytest.raises(ParameterError, match=match):
        DeltaParams.from_yaml(write(tmp_path, r))


def test_missing_and_unknown_keys_are_named(tmp_path):
    r = base()
    del r["l1c"]
    with pytest.raises(ParameterError, match="missing key.*robot.l1c"):
        DeltaParams.from_yaml(write(tmp_path, r))
    r = base()
    r["l3"] = 1.0
    with pytest.raises(ParameterError, match="unknown key.*robot.l3"):
        DeltaParams.from_yaml(write(tmp_path, r))


def test_unassemblable_geometry_is_rejected(tmp_path):
    r = base()
    r.update(a=0.9, b=0.01)   # base far wider than the legs can span to the axis
    with pytest.raises(ParameterError, match="unassemblable|home"):
        DeltaParams.from_yaml(write(tmp_path, r))


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        DeltaParams.from_yaml(tmp_path / "nope.yaml")
    f = tmp_path / "bad.yaml"
    f.write_text("a: [1, 2")
    with pytest.raises(ParameterError, match="not valid YAML"):
        DeltaParams.from_yaml(f)
    f.write_text(textwrap.dedent("""
        controller:
          ros__parameters:
            update_rate: 5000
    """))
    with pytest.raises(ParameterError, match="no .* robot"):
        DeltaParams.from_yaml(f)


def test_payload_change_revalidates():
    P = DeltaParams.default()
    assert P.with_payload(1.0).mp_total == pytest.approx(P.mp_total + 0.5)
    with pytest.raises(ParameterError, match="payload"):
        P.with_payload(-1.0)


# ------------------------------------------------------------------ the nodes' parameter tables
from pathlib import Path  # noqa: E402

from delta_control.control.controller_params import CONTROLLER_PARAMS  # noqa: E402
from delta_control.shared.param_table import Param, expand, markdown  # noqa: E402
from delta_control.sim.servo_params import SERVO_PARAMS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TABLES = {"controller": ("controller.yaml", CONTROLLER_PARAMS), "mujoco_servo": ("servo.yaml", SERVO_PARAMS)}
ROS_OWNED = {"use_sim_time"}                 # declared by rclpy itself


def _flat(m, prefix=""):
    for k, v in m.items():
        if isinstance(v, dict):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


@pytest.mark.parametrize("node", TABLES)
def test_the_shipped_yaml_is_the_table_every_key_and_value(node):
    """config/<node>.yaml lists exactly the table's parameters with the table's defaults (the
    robot's values where the table takes them from config/delta.yaml): one source, no drift."""
    fname, table = TABLES[node]
    P = DeltaParams.default()
    doc = yaml.safe_load((ROOT / "config" / fname).read_text())[f"/**/{node}"]["ros__parameters"]
    shipped = {k: v for k, v in _flat(doc) if k not in ROS_OWNED}
    want = {name: (getattr(P, p.from_robot) if p.from_robot else p.default) for name, p in expand(table, P.joint_names)
            if p.in_file}
    assert sorted(shipped) == sorted(want), sorted(set(shipped) ^ set(want))
    wrong = {k: (shipped[k], want[k]) for k in want if shipped[k] != want[k]}
    assert not wrong, wrong


@pytest.mark.parametrize("node", TABLES)
def test_the_docs_show_the_table(node):
    s = (ROOT / "docs" / "interfaces.md").read_text()
    start = s.index(f"<!-- params: {node} -->\n") + len(f"<!-- params: {node} -->\n")
    assert s[start:s.index("\n<!-- /params -->", start)] == markdown(TABLES[node][1]), \
        f"docs/interfaces.md's {node} table is stale: paste `delta-control params {node}`"


def test_a_table_entry_checks_type_and_range_naming_the_key():
    p = Param("gains.{joint}.p", 3000.0, "proportional gain", "N m/rad", 0.0)
    assert p.check(10) == 10.0 and isinstance(p.check(10), float)
    for bad, why in ((-1.0, "outside [0, inf]"), (True, "expected a finite number"), (float("nan"), "finite"),
                     ("3", "finite number")):
        with pytest.raises(ValueError, match=re.escape(why)):
            p.check(bad, "gains.joint_2.p")
    with pytest.raises(ValueError, match="gains.joint_2.p"):
        p.check(-1.0, "gains.joint_2.p")
    assert [n for n, _ in expand([p], ["a", "b"])] == ["gains.a.p", "gains.b.p"]
    with pytest.raises(ValueError, match="one of"):
        Param("mode", "pid", "x", choices=("pid", "pid_ff")).check("nonsense")
    with pytest.raises(ValueError, match="either a default or from_robot"):
        Param("x", None, "no default")
