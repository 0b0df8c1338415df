"""Small rclpy helpers: a timer on the steady clock, a node's side node, a graph endpoint's
name, a DiagnosticStatus."""
from __future__ import annotations


def steady_timer(node, period_s: float, callback, callback_group=None):
    """A timer on the steady (wall) clock: with use_sim_time a node's own timers follow /clock
    and would stop with the servo - exactly when status and diagnostics matter most."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, callback_group=callback_group,
                             clock=Clock(clock_type=ClockType.STEADY_TIME))


PROCESS_REMAPS: list = []      # the process's -r rules but __node / __ns (spin_node sets them)


def side_node(node, name: str):
    """A helper node of `node` (its hot path, its service clients: entities no executor spins)
    in `node`'s namespace, under its own name whatever the command line renames: a process-wide
    ``-r __node:=controller`` (what a launch file's name= gives) would otherwise make three nodes
    called controller.  The process's topic remaps apply to it as to `node`."""
    import rclpy
    return rclpy.create_node(name, namespace=node.get_namespace(), context=node.context,
                             cli_args=["--ros-args", *PROCESS_REMAPS] if PROCESS_REMAPS else None,
                             use_global_arguments=False)


def process_remaps(args) -> list:
    """The ``-r`` / ``--remap`` rules of a command line, but those of the node name and namespace."""
    if "--ros-args" not in args:
        return []
    rest, out = args[args.index("--ros-args") + 1:], []
    for i, a in enumerate(rest):
        if a in ("-r", "--remap") and i + 1 < len(rest):
            target = rest[i + 1].split(":=")[0].rsplit(":", 1)[-1]     # (a node-prefixed rule: its name part)
            if target not in ("__node", "__name", "__ns"):
                out += ["-r", rest[i + 1]]
    return out


def fq_name(endpoint_info) -> str:
    """Fully qualified node name of a graph endpoint (``/ns/name``)."""
    ns = endpoint_info.node_namespace.rstrip("/")
    return f"{ns}/{endpoint_info.node_name}"


def diag_status(name: str, hardware_id: str, level: int, message: str, values: dict):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    st = DiagnosticStatus()
    st.level = bytes([level]) if isinstance(DiagnosticStatus().level, bytes) else level
    st.name, st.hardware_id, st.message = name, hardware_id, message
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.6f}" if abs(v) >= 1e6 else f"{v:.6g}"     # epoch times keep their microseconds
        return str(v)
    st.values = [KeyValue(key=str(k), value=fmt(v)) for k, v in values.items()]
    return st
