"""Every ROS name the package uses, in one place.

Names are relative: they resolve in the node's namespace, so that at the root they are
``/delta/servo/joint_feedback``, ``/joint_states``, ``/clock``, ... and under
``-r __ns:=/robot1`` (or a launch file's ``namespace``) ``/robot1/delta/servo/joint_feedback``,
``/robot1/joint_states``, ``/robot1/clock``: one robot per namespace, several on one domain.
Shared between robots: /tf and /tf_static (frames carry the robot's ``frame_prefix``),
/diagnostics (status names carry the robot), /rosout, /parameter_events.
"""
from __future__ import annotations

# the servo's side (the drive bus)
FEEDBACK = "delta/servo/joint_feedback"
COMMAND = "delta/servo/effort_command"
DRIVE_STATE = "delta/servo/drive_state"
PLATFORM_POSITION = "delta/servo/platform_position"
SAMPLES = "delta/servo/samples"
ENABLE = "delta/servo/enable"
RESET = "delta/servo/reset"
CLOCK = "clock"                       # each robot's sim time: two simulations cannot share one clock
# the controller's side (its own topics are ~/...)
JOINT_STATES = "joint_states"
ROBOT_DESCRIPTION = "robot_description"
# shared by every robot on the domain
TF = "/tf"
TF_STATIC = "/tf_static"
DIAGNOSTICS = "/diagnostics"

AUTO = "auto"                         # frame_prefix: taken from the namespace


def namespace_prefix(node) -> str:
    """'' at the root namespace, 'robot1/' under /robot1 (nested: 'cell/robot1/')."""
    ns = node.get_namespace().strip("/")
    return f"{ns}/" if ns else ""


def frame_prefix(node, value: str) -> str:
    """The prefix of every TF frame this node sends: the parameter's value, or for 'auto' the
    namespace's (robot_state_publisher's frame_prefix convention: 'robot1/delta_base')."""
    return namespace_prefix(node) if value == AUTO else value


def diagnostic_name(node, what: str) -> str:
    """A /diagnostics status name that says which robot it is about: 'delta_control: <what>' at
    the root, 'robot1/delta_control: <what>' under /robot1."""
    return f"{namespace_prefix(node)}delta_control: {what}"


def node_name(node, name: str) -> str:
    """A node name relative to `node`'s namespace (or absolute) as a fully qualified name."""
    if name.startswith("/"):
        return name
    ns = node.get_namespace().rstrip("/")
    return f"{ns}/{name}"
