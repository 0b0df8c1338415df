"""A node's parameters from its table, and the command line's parameter files and overrides
checked before anything starts: a bad value, an unknown key, a file that cannot apply or a -p
that a file would shadow exits 2 naming it."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor

from ...model.params import DeltaParams, ParameterError, default_config_path, robot_section, yaml_error_text


def declare(node, name: str, default: Any, description: str = "", read_only: bool = False):
    d = ParameterDescriptor(dynamic_typing=True, description=description, read_only=read_only)
    node.declare_parameter(name, default, d)
    return node.get_parameter(name).value


def declare_table(node, table, P: DeltaParams) -> dict[str, Any]:
    """Declare every parameter of a node's table (per-joint entries for P's joints) with its
    description, unit, range and read-only flag, and return name -> validated value.  Raises
    ParameterError naming the key."""
    from ...shared.param_table import expand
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
        from ...shared.param_table import expand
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


def fail_startup(node_name: str, err: Exception) -> int:
    """Print a parameter error the way a user needs it, and return the exit code."""
    sys.stderr.write(f"[{node_name}] invalid parameters, not starting: {err}\n")
    return 2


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
