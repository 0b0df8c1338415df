"""The message packages make venv builds (interfaces/: the control_msgs subset, tf2_msgs/TFMessage)
are upstream's types: their RIHS01 type hashes - what ROS 2 Jazzy uses to match publishers,
subscribers and action clients - equal upstream's, so MoveIt and the ros2 tools talk to them.

Oracle: the hashes upstream's control_msgs 5.x (jazzy) and tf2_msgs have, as a ROS 2 Jazzy system
with ros2_control and MoveIt reports them (their first and last digits are in
../shared/research/interfaces_from_pypi.md; the whole strings are what rosbags' own RIHS01
implementation computes from upstream's field lists, and match those digits).  Checked twice:
the hashes rosidl wrote when it built our package, and rosbags' hash of our interface files."""
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UPSTREAM = {
    "control_msgs/msg/JointTrajectoryControllerState":
        "RIHS01_51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480",
    "control_msgs/action/FollowJointTrajectory_Goal":
        "RIHS01_8a9060704b269608f5a340934cc26e66869dd14bdac29e2e7fd9ec8b9882d205",
    "control_msgs/action/FollowJointTrajectory_Result":
        "RIHS01_8002e99ed2c14c6faa522f2a93c26d744c5982f254f9e98ff9c6f19789bdb220",
    "control_msgs/action/FollowJointTrajectory_Feedback":
        "RIHS01_3fd0aaecf71725121ae1ff7f01098a5e0da581e672be18a6b2c286cb43d96b49",
    "tf2_msgs/msg/TFMessage":
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    # ~/query_state: the hashes rosidl_generator_c wrote into upstream control_msgs' (jazzy, 5.x)
    # query_trajectory_state__description.c
    "control_msgs/srv/QueryTrajectoryState":
        "RIHS01_4a0935dffef18bc5b9e101c9d03d84e681ecd4cebd724b8f11fde008751a325a",
    "control_msgs/srv/QueryTrajectoryState_Request":
        "RIHS01_ec3322824b7a1ee850e03ff951f48b10395cab62a5a5662da32000f8b06aa791",
    "control_msgs/srv/QueryTrajectoryState_Response":
        "RIHS01_f7b920129b8d5841312bcb89e6275508e19b3735a371b2df6e417447a44ea5db",
}


def _installed_json(pkg: str, kind: str, name: str) -> Path:
    """The type description rosidl installed with the package that imports here."""
    import importlib
    mod = importlib.import_module(f"{pkg}.{kind}")
    for root in [Path(sys.prefix), *(Path(p) for p in __import__("os").environ.get("AMENT_PREFIX_PATH", "").split(":") if p)]:
        f = root / "share" / pkg / kind / f"{name}.json"
        if f.exists():
            return f
    raise AssertionError(f"{pkg}/{kind}/{name}.json not found next to {mod.__file__}")


@pytest.mark.parametrize("full", sorted(UPSTREAM))
def test_the_built_interfaces_have_upstreams_type_hashes(full):
    pkg, kind, name = full.split("/")
    base = name.split("_")[0] if kind in ("action", "srv") else name
    hashes = {h["type_name"]: h["hash_string"] for h in json.loads(_installed_json(pkg, kind, base).read_text())["type_hashes"]}
    assert hashes[full] == UPSTREAM[full]


def test_our_interface_files_hash_like_upstream_by_an_independent_implementation():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    src = REPO / "interfaces"
    types = {}
    for m in ("JointTolerance", "JointComponentTolerance", "JointTrajectoryControllerState"):
        types.update(get_types_from_msg((src / "control_msgs" / "msg" / f"{m}.msg").read_text(), f"control_msgs/msg/{m}"))
    goal, result, feedback = (src / "control_msgs" / "action" / "FollowJointTrajectory.action").read_text().split("\n---\n")
    goal = goal.replace("\nJointTolerance[]", "\ncontrol_msgs/JointTolerance[]").replace(
        "\nJointComponentTolerance[]", "\ncontrol_msgs/JointComponentTolerance[]")
    for part, text in (("Goal", goal), ("Result", result), ("Feedback", feedback)):
        types.update(get_types_from_msg(text, f"control_msgs/action/FollowJointTrajectory_{part}"))
    request, response = (src / "control_msgs" / "srv" / "QueryTrajectoryState.srv").read_text().split("\n---\n")
    for part, text in (("Request", request), ("Response", response)):     # (rosbags files a name under .../msg/)
        (_, fields), = get_types_from_msg(text, f"control_msgs/srv/QueryTrajectoryState_{part}").items()
        types[f"control_msgs/srv/QueryTrajectoryState_{part}"] = fields
    ts.register(types)
    for full, want in UPSTREAM.items():
        if full.startswith("control_msgs") and full != "control_msgs/srv/QueryTrajectoryState":  # (a service: no message)
            assert ts.hash_rihs01(full) == want, full
    ours = get_typestore(Stores.EMPTY)
    ours.register(get_types_from_msg((src / "tf2_msgs" / "msg" / "TFMessage.msg").read_text(), "tf2_msgs/msg/TFMessage"))
    ours.register({k: v for k, v in ts.fielddefs.items() if k.startswith(("geometry_msgs", "std_msgs", "builtin_interfaces"))})
    assert ours.hash_rihs01("tf2_msgs/msg/TFMessage") == UPSTREAM["tf2_msgs/msg/TFMessage"]


def test_a_changed_field_changes_the_hash():
    """The check can fail: one field renamed is another type."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    text = (REPO / "interfaces" / "control_msgs" / "msg" / "JointTrajectoryControllerState.msg").read_text()
    ts.register(get_types_from_msg(text.replace("speed_scaling_factor", "speed_scaling"),
                                   "control_msgs/msg/JointTrajectoryControllerState"))
    assert ts.hash_rihs01("control_msgs/msg/JointTrajectoryControllerState") != \
        UPSTREAM["control_msgs/msg/JointTrajectoryControllerState"]
