"""Declarative parameter tables (no ROS): every parameter of a node once, with its default,
range, unit, description and whether it may change at run time.

The nodes declare their ROS parameters from their table (``ros/plumbing/params.py: declare_table``), the
config objects take their defaults from it (``defaults``), and ``test/test_params.py`` holds the
shipped YAML files and the parameter lists of docs/interfaces.md to it.  A name containing ``{joint}`` stands for
one parameter per joint (``gains.{joint}.p`` -> ``gains.joint_1.p`` ...).  ``from_robot`` names a
``DeltaParams`` attribute whose value (from config/delta.yaml) is the default, so that shared
robot values have one source.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

Value = bool | int | float | str


@dataclass(frozen=True)
class Param:
    name: str
    default: Value | None
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    integer: bool = False
    live: bool = False                 # may change at run time (else read-only once declared)
    lo_open: bool = False              # lo itself is outside the range: (lo, hi]
    from_robot: str = ""               # default = this DeltaParams attribute
    # False: a deployment setting kept out of the shipped files (autostart, frame_prefix): a node's
    # section in a file would win over what a launch file gives every node (rcl's precedence)
    in_file: bool = True

    def __post_init__(self):
        if (self.default is None) == (not self.from_robot):
            raise ValueError(f"{self.name}: give either a default or from_robot")
        if self.default is not None:
            self.check(self.default, self.name)

    @property
    def kind(self) -> type:
        if self.choices or isinstance(self.default, str):
            return str
        if isinstance(self.default, bool):
            return bool
        return int if self.integer else float

    def range_text(self) -> str:
        if self.choices:
            return " | ".join(self.choices)
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}]"

    def check(self, v: Any, name: str | None = None) -> Value:
        """The value, converted (int/float), or ValueError naming the parameter."""
        name = name or self.name
        k = self.kind
        if k is bool:
            if not isinstance(v, bool):
                raise ValueError(f"{name}: expected true/false, got {v!r}")
            return v
        if k is str:
            if not isinstance(v, str):
                raise ValueError(f"{name}: expected a string, got {v!r}")
            if self.choices and v not in self.choices:
                raise ValueError(f"{name}: one of {list(self.choices)}, got {v!r}")
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, float) and not math.isfinite(v)):
            raise ValueError(f"{name}: expected a finite number, got {v!r}")
        if self.integer and not float(v).is_integer():
            raise ValueError(f"{name}: expected an integer, got {v!r}")
        if (self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo))
                or self.hi is not None and v > self.hi):
            raise ValueError(f"{name}: {v} outside {self.range_text()}")
        return int(v) if self.integer else float(v)


def expand(table: Iterable[Param], joints: Iterable[str]) -> list[tuple[str, Param]]:
    """(concrete name, entry) for every parameter, per-joint entries once per joint."""
    out = []
    for p in table:
        if "{joint}" in p.name:
            out += [(p.name.format(joint=j), p) for j in joints]
        else:
            out.append((p.name, p))
    return out


def defaults(table: Iterable[Param]) -> dict[str, Value | None]:
    """Table name -> default (None where the robot parameters give it)."""
    return {p.name: p.default for p in table}


def entry(table: Iterable[Param], name: str) -> Param:
    for p in table:
        if p.name == name:
            return p
    raise KeyError(name)


def markdown(table: Iterable[Param]) -> str:
    """A node's parameter table as markdown (docs/interfaces.md; test_params.py holds it to this)."""
    rows = ["| parameter | default | range | unit | at run time | description |", "|---|---|---|---|---|---|"]
    for p in table:
        name = p.name.replace("{joint}", "<joint>")
        if p.from_robot:
            default = f"robot.{p.from_robot}"
        elif isinstance(p.default, bool):
            default = str(p.default).lower()
        else:
            default = f"{p.default:g}" if isinstance(p.default, float) else str(p.default)
        cells = (f"`{name}`", default, p.range_text(), p.unit, "live" if p.live else "read-only", p.description)
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows)
