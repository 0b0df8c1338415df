"""Thin rclpy helpers shared by the nodes: parameters (and their files), QoS, steady-clock timers,
graph names, diagnostics, and the spin/exit wrapper.

QoS (documented in docs/interfaces.md):
  * hot topics (effort command, joint feedback, 5 kHz): publishers RELIABLE, KEEP_LAST 1000
    (200 ms), so a reliable reader (lockstep, a recorder) can subscribe and have a sample it missed
    in a stall sent again.  Not deeper: with 5000 (1 s) a lagging recorder's repair traffic
    starved the servo at normal priority into a stale-feedback FAULT (bench, 2 of 2 runs; none at
    1000, 200 or 10 in 2 runs each); shallower loses messages: under SCHED_FIFO the demo lost up
    to 0.3 % at 10 and 1.7 % once at 200, none in 3 of 3 runs at 1000; realtime readers take BEST_EFFORT and only
    the newest sample; lockstep readers take RELIABLE (a lost sample would stall lockstep).
  * state topics (/joint_states, ~/reference, platform, error, 1 kHz; /clock): RELIABLE,
    KEEP_LAST 1000 (1 s at 1 kHz), for the same reason.
  * ~/status and /delta/servo/drive_state: publishers RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 50, so
    a recorder that missed a brief state can have it again; readers that want only the current
    state subscribe with depth 1 (LATCHED) and late joiners get the newest.
  * /diagnostics: the ROS default (RELIABLE, KEEP_LAST 10).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..model.params import DeltaParams, ParameterError, default_config_path, robot_section, yaml_error_text

HOT_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
HOT_SUB_REALTIME = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
HOT_SUB_LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

def declare(node, name: str, default: Any, description: str = "", read_only: bool = False):
    d = ParameterDescriptor(dynamic_typing=True, description=description, read_only=read_only)
    node.declare_parameter(name, default, d)
    return node.get_parameter(name).value


def declare_table(node, table, P: DeltaParams) -> dict[str, Any]:
    """Declare every parameter of a node's table (per-joint entries for P's joints) with its
    description, unit, range and read-only flag, and return name -> validated value.  Raises
    ParameterError naming the key."""
    from ..shared.param_table import expand
    out = {}
    for name, prm in expand(table, P.joint_names):
        default = getattr(P, prm.from_robot) if prm.from_robot else prm.default
        text = prm.description + (f" [{prm.unit}]" if prm.unit else "")
        d = ParameterDescriptor(dynamic_typing=True, description=text, read_only=not prm.live,
                                additional_constraints=prm.range_text())
        node.declare_parameter(name, default, d)
        try:
            out[name] = prm.check(node.get_parameter(name).value, name)
        except ValueError as e:
            raise ParameterError(str(e)) from None
    return out


@dataclass
class DeclaredParams:
    """A node's parameters as declared and validated: the robot's (``robot.*``) and its table's
    (name -> value).  The lifecycle shell keeps it across configure / cleanup, and live changes
    update it, so that the next configure starts from the values in force."""
    P: DeltaParams
    values: dict
    table: tuple

    def proposed(self, params) -> tuple[dict, DeltaParams]:
        """(values, robot parameters) with rclpy Parameters applied, each checked against its
        table entry (robot.payload against the robot's rules); ValueError naming the first bad
        one.  Nothing is taken: the caller validates the whole, applies it, then ``take``s it."""
        from ..shared.param_table import expand
        entries = dict(expand(self.table, self.P.joint_names))
        values, P = dict(self.values), self.P
        for prm in params:
            if prm.name == "robot.payload":
                try:
                    P = P.with_payload(prm.value)
                except (ValueError, TypeError) as e:
                    raise ValueError(f"robot.payload: {e}") from None
                continue
            if prm.name not in entries:
                raise ValueError(f"{prm.name}: cannot change at run time")
            values[prm.name] = entries[prm.name].check(prm.value, prm.name)
        return values, P

    def take(self, values: dict, P: DeltaParams) -> None:
        self.values, self.P = values, P

    def change(self, params) -> str:
        """proposed + take: '' or the reason for refusing them all (nothing taken)."""
        try:
            self.take(*self.proposed(params))
        except ValueError as e:
            return str(e)
        return ""


def declare_robot(node) -> DeltaParams:
    """Declare every ``robot.*`` parameter (defaults: the packaged config/delta.yaml) and build
    the validated dataclass.  Raises ParameterError naming the bad key."""
    import yaml
    path = default_config_path()
    defaults = robot_section(yaml.safe_load(path.read_text()), str(path))
    flat = {}
    for k, v in defaults.items():
        flat[k] = declare(node, f"robot.{k}", v, read_only=(k != "payload"))
    return DeltaParams.from_mapping(flat, source=f"node {node.get_name()} parameters")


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


def fail_startup(node_name: str, err: Exception) -> int:
    """Print a parameter error the way a user needs it, and return the exit code."""
    sys.stderr.write(f"[{node_name}] invalid parameters, not starting: {err}\n")
    return 2


EXECUTOR_THREADS = 4      # a waiting transition holds one; parameters, services, the action, timers share the rest


def spin_node(name: str, make, argv=None) -> int:
    """Run a node with a real-time thread: our own SIGINT/SIGTERM handling stops the loop
    thread BEFORE the rclpy context goes away (rclpy's handler would pull it from under a
    publishing loop), a MultiThreadedExecutor spins the nodes (a transition that waits for the
    drives holds one of its threads, in the lifecycle callback group), and a dead loop thread
    ends the process.  A signal is obeyed in any state, start-up included: waits inside a
    transition end at once (ManagedNode.interrupt).  Every way out (signal, dead loop, error)
    first lets the node make its hardware safe (``prepare_exit``: the controller's controlled
    stop, then the drives off)."""
    import signal
    import threading

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    args = list(sys.argv if argv is None else argv)
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if "-h" in own or "--help" in own:
        mod = sys.modules.get(make.__module__)
        print(f"usage: ros2 run delta_control {name} [--ros-args "
              f"--params-file FILE ... -p {name}:KEY:=VALUE ...]\n\n{(mod.__doc__ or '').strip()}\n\n"
              f"Parameters: delta-control params {name}")
        return 0
    if own:
        return fail_startup(name, ParameterError(f"unknown arguments {own}: this node takes only --ros-args "
                                                 "(see --help)"))
    try:
        check_params_files(args)
        check_shadowed_overrides(NODE_NAMES.get(name, (name,)), args)
        overrides = node_prefixed_overrides(NODE_NAMES.get(name, (name,)), args)
        PROCESS_REMAPS[:] = process_remaps(args)
    except ParameterError as e:
        return fail_startup(name, e)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:                 # rcl's argument parser: one line, not a traceback
        return fail_startup(name, ParameterError(f"bad --ros-args: {str(e).splitlines()[0]}"))
    from .entry import STOP as stop, install_handlers
    prev = install_handlers()           # (already in since the entry point started: a signal then counts too)
    code = 0
    node = None
    try:
        if stop.is_set():
            sys.stderr.write(f"[{name}] stopped during start-up (nothing was running)\n")
            return 0
        try:
            node = make(overrides=overrides)
            for w in check_unknown_parameters(node.spun_nodes(), args):
                node.log.warn(w)
        except (ParameterError, ValueError) as e:
            if node is not None:
                for n in node.all_nodes():
                    n.destroy_node()
            return fail_startup(name, e)
        ex = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
        for n in node.spun_nodes():
            ex.add_node(n)
        node.start()
        try:
            while not stop.is_set():
                try:
                    ex.spin_once(timeout_sec=0.05)
                except Exception as e:     # a callback failed: said in one line, the node runs on
                    import traceback
                    where = traceback.extract_tb(e.__traceback__)[-1]
                    node.log.error(f"{name}: a callback failed: {type(e).__name__}: {e} "
                                   f"({where.filename}:{where.lineno}); running on")
                if not node.alive():
                    node.log.fatal(f"{name}: real-time loop died: {node.loop_error()!r}; exiting")
                    code = 1
                    break
                if node.exit_code is not None:
                    code = node.exit_code
                    break
        finally:
            node.interrupt()                   # a transition under way (autostart, activate) ends first
            node.prepare_exit()
            node.stop()
        node.shutdown_report()
        ex.shutdown(timeout_sec=0.5)
        for n in node.all_nodes():
            n.destroy_node()
        return code
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
        if rclpy.ok():
            rclpy.shutdown()


_SECTION_WILDCARDS = ("/**", "**", "/*", "*")
NODE_NAMES = {"bringup": ("mujoco_servo", "controller")}     # the nodes of a process, where not its name


def _params_files(args) -> list[str]:
    if "--ros-args" not in args:
        return []
    rest = args[args.index("--ros-args") + 1:]
    return [rest[i + 1] for i, a in enumerate(rest) if a == "--params-file" and i + 1 < len(rest)]


def _flat_keys(m, prefix=""):
    for k, v in m.items():
        if isinstance(v, dict):
            yield from _flat_keys(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


def check_unknown_parameters(nodes, args) -> list[str]:
    """Every key that a parameter file gives a node of this process (its own section, or a
    wildcard section: then to any of them) must be a parameter that node declared: a typo
    (``robot.paylaod``) is an error naming the closest known key.  Returns warnings, e.g. a file
    that has no section for any node here (legal: one file may serve several processes)."""
    import difflib

    import yaml
    names = [n.get_fully_qualified_name() for n in nodes]
    known = [set(n.list_parameters([], 0).names) for n in nodes]
    warnings = []
    if not nodes:
        return warnings

    def check(path, sec, keys, allowed):
        rp = (doc[sec] or {}).get("ros__parameters") if isinstance(doc[sec], dict) else None
        if not isinstance(rp, dict):
            raise ParameterError(f"parameter file {path}: section {sec!r} has no 'ros__parameters' mapping")
        for key in _flat_keys(rp):
            if key not in allowed:
                near = difflib.get_close_matches(key, sorted(allowed), n=1, cutoff=0.6)
                raise ParameterError(f"{path}: unknown parameter {key!r} in section {sec!r}"
                                     + (f"; did you mean {near[0]!r}?" if near else ""))
    for path in _params_files(args):
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
        found = False
        for sec in doc:
            mine = [kn for me, kn in zip(names, known) if section_matches(sec, me)]
            if mine:
                found = True                 # a wildcard section may serve any of them
                check(path, sec, None, set().union(*mine) if sec in _SECTION_WILDCARDS else set.intersection(*mine))
        if not found:
            who = names[0] if len(names) == 1 else ", ".join(names)
            warnings.append(f"parameter file {path} has no section for {who} (it has {list(doc)}); "
                            "nothing in it applies to this node" + ("s" if len(names) > 1 else ""))
    return warnings


def section_matches(section: str, fqn: str) -> bool:
    """Does a parameter file's section name apply to the node `fqn` (rclpy's rule: '/**' any
    number of namespace levels, '/*' one; a name without a leading slash is absolute)?"""
    import re
    s = section if section.startswith("/") else "/" + section
    parts = re.split(r"(/\*\*|/\*)", s)
    rx = "".join({"/**": r"(/[^/]+)*", "/*": r"/[^/]+"}.get(p, re.escape(p)) for p in parts)
    return re.fullmatch(rx, fqn) is not None


def node_prefixed_overrides(node_names, args) -> dict:
    """The ``-p NODE:key:=value`` overrides for the nodes of this process, as rclpy Parameters
    per node name.  rcl applies this form only to a node at the root namespace (``controller``
    means ``/controller``); passed to the node as its parameter_overrides they apply in any
    namespace (``-r __ns:=/robot1``), after every parameter file, as at the root."""
    import yaml
    from rclpy.parameter import Parameter
    if "--ros-args" not in args:
        return {}
    rest = args[args.index("--ros-args") + 1:]
    out: dict = {}
    for i, a in enumerate(rest):
        if a not in ("-p", "--param") or i + 1 >= len(rest) or ":=" not in rest[i + 1]:
            continue
        lhs, value = rest[i + 1].split(":=", 1)
        node, _, key = lhs.rpartition(":")
        if node not in node_names:
            continue
        try:
            v = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError as e:
            raise ParameterError(f"-p {lhs}:={value}: not a YAML value ({yaml_error_text(e)})") from None
        try:
            out.setdefault(node, []).append(Parameter(key, value=v))
        except TypeError as e:
            raise ParameterError(f"-p {lhs}:={value}: {e}") from None
    return out


def check_shadowed_overrides(node_names, args) -> None:
    """A global ``-p key:=value`` loses to a parameter file's entry for the node itself (rcl's
    precedence: a node's own section wins over a global override), so it would be ignored
    without a word: ParameterError naming the file and the node-prefixed form that applies."""
    import yaml
    if "--ros-args" not in args:
        return
    rest = args[args.index("--ros-args") + 1:]
    plain = [rest[i + 1].split(":=")[0] for i, a in enumerate(rest)
             if a in ("-p", "--param") and i + 1 < len(rest) and ":=" in rest[i + 1]
             and ":" not in rest[i + 1].split(":=")[0]]
    for path in _params_files(args):
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
        for name in node_names:
            sec = next((k for k in doc if k not in _SECTION_WILDCARDS and section_matches(k, f"/{name}")), None)
            rp = (doc.get(sec) or {}).get("ros__parameters") if sec else None
            keys = set(_flat_keys(rp)) if isinstance(rp, dict) else set()
            for key in plain:
                if key in keys:
                    raise ParameterError(f"-p {key}:=... would be overridden by {path}'s {sec!r} section (rcl gives a "
                                         f"node's own section precedence over a global -p); write "
                                         f"-p {name}:{key}:=... instead")


def check_params_files(args) -> None:
    """Every ``--params-file`` after ``--ros-args`` must exist and be a YAML mapping (rcl's own
    error for a missing file is a traceback)."""
    import yaml
    if "--ros-args" not in args:
        return
    rest = args[args.index("--ros-args") + 1:]
    for i, a in enumerate(rest):
        if a == "--params-file":
            if i + 1 >= len(rest):
                raise ParameterError("--params-file needs a file name")
            path = rest[i + 1]
            try:
                with open(path) as f:
                    doc = yaml.safe_load(f)
            except OSError as e:
                raise ParameterError(f"parameter file {path}: {e.strerror}") from None
            except yaml.YAMLError as e:
                raise ParameterError(f"parameter file {path}: not valid YAML: {yaml_error_text(e)}") from None
            if not isinstance(doc, dict):
                raise ParameterError(f"parameter file {path}: expected '<node>: ros__parameters: ...' at the top")


class LoopNode:
    """What the two nodes' workers share (ros/lifecycle.py makes one at configure): a real-time
    thread that owns the core objects, and a queue through which the executor thread runs work on
    it (transitions, services, parameter changes).

    Subclasses set ``self.node`` (the lifecycle node, spun), ``self.ops`` (queue.Queue),
    ``self.loop`` (DeadlineLoop or None), ``self._thread``, ``self._stop``, and list the nodes
    they create themselves in ``side_nodes()`` (destroyed at cleanup)."""

    def prepare_exit(self) -> None:
        """Make the hardware safe before the node goes quiet (override)."""

    def run_op(self, fn, timeout: float = 2.0):
        """Run fn on the loop thread between two ticks and return its result."""
        import threading
        done, box = threading.Event(), {}

        def op():
            box["r"] = fn()
            done.set()
        self.ops.put(op)
        if not done.wait(timeout):
            return False, f"{self.node.get_name()} loop did not answer within {timeout} s"
        return box["r"]

    def drain_ops(self) -> None:
        # empty() first: no exception raised and caught on every 5 kHz tick
        while not self.ops.empty():
            self.ops.get_nowait()()

    def stop(self) -> None:
        self._stop.set()
        if self.loop is not None:
            self.loop.stop()
        if self._thread is not None:
            self._thread.join(1.0)

    def alive(self) -> bool:
        t = self._thread                      # (None until start(): not started is not dead)
        return t is None or t.is_alive()

    def loop_error(self):
        return None if self.loop is None else self.loop.error
