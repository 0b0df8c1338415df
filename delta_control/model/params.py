"""Robot parameters: one dataclass, loaded from a ROS 2 parameter YAML file or a ROS node.

The file format is the standard ROS 2 parameter file (``<node>: ros__parameters: ...``); the
robot's values live under the ``robot`` key (``robot.a``, ``robot.l1``, ...).  The default file is
``config/delta.yaml`` (installed as ``share/delta_control/config/delta.yaml``).

All values are SI (m, kg, kg m^2, rad, m/s^2); see ``config/delta.yaml`` for the meaning of
every key and the paper table it comes from.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

PREFIX = "robot"


class ParameterError(ValueError):
    """A parameter file or value is invalid. The message names the key and says why."""


def _package_share_candidates(filename: str) -> list[Path]:
    pkg = Path(__file__).resolve().parent.parent              # delta_control/
    here = pkg
    cands = [
        pkg.parent / "config" / filename,                        # source tree / editable install
        Path(sys.prefix) / "share" / "delta_control" / "config" / filename,
    ]
    # colcon install: <install>/delta_control/lib/pythonX.Y/site-packages/delta_control/
    for up in here.parents:
        c = up / "share" / "delta_control" / "config" / filename
        if c not in cands:
            cands.append(c)
    return cands


def default_config_path(filename: str = "delta.yaml") -> Path:
    """Locate a packaged config file (env ``DELTA_CONTROL_CONFIG_DIR`` overrides)."""
    env = os.environ.get("DELTA_CONTROL_CONFIG_DIR")
    if env:
        return Path(env) / filename
    for c in _package_share_candidates(filename):
        if c.is_file():
            return c
    raise ParameterError(f"cannot find the packaged parameter file {filename!r}; "
                         f"looked in {[str(c) for c in _package_share_candidates(filename)]}")


def _num(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParameterError(f"{PREFIX}.{key}: expected a number, got {v!r} ({type(v).__name__})"
                             + (" - note YAML reads 1e-4 as a string, write 1.0e-4" if isinstance(v, str) else ""))
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError(f"{PREFIX}.{key}: must be finite, got {v}")
    return v


def yaml_error_text(e: Exception) -> str:
    """A YAML parse error on one line: the problem and where ("line 1, column 8")."""
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    mark = getattr(e, "problem_mark", None)
    return f"{problem} (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else problem


@dataclass(frozen=True)
class DeltaParams:
    """Geometry, mass properties and limits of the Delta robot (SI units, paper's frames).

    Base frame: origin at the centre of the fixed base, z pointing down (gravity is +z).
    Leg i sits at angle ``phi[i]`` about z; ``theta[i]`` is its actuated arm angle, positive
    pointing down (u1 = [cos theta, 0, sin theta] in the leg frame).
    """

    a: float
    b: float
    l1: float
    l2: float
    phi: tuple[float, float, float]
    m1: float
    m2: float
    m_platform: float
    payload: float
    max_payload: float
    l1c: float
    I1: float
    gear_ratio: float
    motor_inertia: float
    gravity: float
    joint_names: tuple[str, str, str]
    home: tuple[float, float, float]
    theta_min: float
    theta_max: float
    serial_margin: float
    parallel_margin: float
    drive_torque_limit: float
    max_velocity: float
    max_acceleration: float

    # ---- derived quantities (paper Eqs 19-21) ----
    @property
    def mp_total(self) -> float:
        """kg, translating mass: platform + payload + the three rod-end point masses (m_p + 3 m2)."""
        return self.m_platform + self.payload + 3.0 * self.m2

    @property
    def arm_inertia(self) -> float:
        """kg m^2, gamma^2 I_m + I_1 + m2 l1^2 (Eq 21; Eq 19 misprints m1 for m2)."""
        return self.gear_ratio ** 2 * self.motor_inertia + self.I1 + self.m2 * self.l1 ** 2

    @property
    def arm_gravity(self) -> float:
        """N m, (m1 l1c + m2 l1) g: the arm's gravity torque amplitude (times cos theta)."""
        return (self.m1 * self.l1c + self.m2 * self.l1) * self.gravity

    def with_payload(self, payload: float) -> "DeltaParams":
        return dataclasses.replace(self, payload=_num("payload", payload)).validated()

    # ---- loading ----
    @classmethod
    def from_mapping(cls, m: Mapping[str, Any], source: str = "<mapping>") -> "DeltaParams":
        """Build from a flat or nested mapping of the ``robot`` keys (no prefix)."""
        flat = dict(_flatten(m))
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in flat]
        if missing:
            raise ParameterError(f"{source}: missing key(s) {', '.join(PREFIX + '.' + k for k in missing)}")
        unknown = sorted(set(flat) - set(names))
        if unknown:
            raise ParameterError(f"{source}: unknown key(s) {', '.join(PREFIX + '.' + k for k in unknown)}")
        kw: dict[str, Any] = {}
        for n in names:
            v = flat[n]
            if n == "home":
                if not isinstance(v, (list, tuple)) or len(v) != 3:
                    raise ParameterError(f"{PREFIX}.home: expected [x, y, z] in m, got {v!r}")
                kw[n] = tuple(_num(f"home[{i}]", x) for i, x in enumerate(v))
            elif n == "phi":
                if not isinstance(v, (list, tuple)) or len(v) != 3:
                    raise ParameterError(f"{PREFIX}.phi: expected a list of 3 angles in rad, got {v!r}")
                kw[n] = tuple(_num(f"phi[{i}]", x) for i, x in enumerate(v))
            elif n == "joint_names":
                if (not isinstance(v, (list, tuple)) or len(v) != 3
                        or not all(isinstance(s, str) and s for s in v) or len(set(v)) != 3):
                    raise ParameterError(f"{PREFIX}.joint_names: expected 3 distinct non-empty names, got {v!r}")
                kw[n] = tuple(v)
            else:
                kw[n] = _num(n, v)
        try:
            return cls(**kw).validated()
        except ParameterError as e:
            raise ParameterError(f"{source}: {e}") from None

    @classmethod
    def from_yaml(cls, path: str | os.PathLike | None = None) -> "DeltaParams":
        """Load a ROS 2 parameter file; takes the first node section that has ``robot`` keys."""
        path = Path(path) if path is not None else default_config_path()
        try:
            doc = yaml.safe_load(path.read_text())
        except OSError as e:
            raise ParameterError(f"{path}: cannot read parameter file: {e}") from None
        except yaml.YAMLError as e:
            raise ParameterError(f"{path}: not valid YAML: {yaml_error_text(e)}") from None
        return cls.from_mapping(robot_section(doc, str(path)), source=str(path))

    @classmethod
    def default(cls) -> "DeltaParams":
        """The paper's robot, from the packaged ``config/delta.yaml``."""
        return cls.from_yaml(None)

    # ---- validation ----
    def validated(self) -> "DeltaParams":
        pos = ["a", "b", "l1", "l2", "m1", "m_platform", "l1c", "I1", "gear_ratio",
               "drive_torque_limit", "max_velocity", "max_acceleration", "max_payload"]
        for k in pos:
            if not getattr(self, k) > 0.0:
                raise ParameterError(f"{PREFIX}.{k}: must be > 0, got {getattr(self, k)}")
        for k in ["m2", "payload", "motor_inertia", "gravity", "serial_margin", "parallel_margin"]:
            if getattr(self, k) < 0.0:
                raise ParameterError(f"{PREFIX}.{k}: must be >= 0, got {getattr(self, k)}")
        if self.payload > self.max_payload:
            raise ParameterError(f"{PREFIX}.payload: {self.payload} kg exceeds the rated payload "
                                 f"{PREFIX}.max_payload {self.max_payload} kg")
        if self.b >= self.a + self.l1 + self.l2:
            raise ParameterError(f"{PREFIX}.b: platform radius {self.b} cannot be reached by the legs")
        if self.l2 <= self.l1 * 0.5:
            raise ParameterError(f"{PREFIX}.l2: link 2 ({self.l2} m) must be longer than half of link 1 "
                                 f"({self.l1} m) for a usable Delta workspace")
        if self.l1c > self.l1:
            raise ParameterError(f"{PREFIX}.l1c: centre of mass {self.l1c} m lies beyond link 1 ({self.l1} m)")
        if self.I1 < self.m1 * self.l1c ** 2:
            raise ParameterError(f"{PREFIX}.I1: {self.I1} kg m^2 about the motor axis is below m1 l1c^2 = "
                                 f"{self.m1 * self.l1c ** 2:.3g} (parallel-axis theorem: impossible)")
        if not self.theta_min < self.theta_max:
            raise ParameterError(f"{PREFIX}.theta_min/theta_max: need theta_min < theta_max, got "
                                 f"{self.theta_min} >= {self.theta_max}")
        if not (-math.pi < self.theta_min and self.theta_max < math.pi):
            raise ParameterError(f"{PREFIX}.theta_min/theta_max: must lie in (-pi, pi)")
        s = sorted(((p + math.pi) % (2 * math.pi)) for p in self.phi)
        gaps = [s[1] - s[0], s[2] - s[1], 2 * math.pi - s[2] + s[0]]
        if min(gaps) < math.radians(30.0):
            raise ParameterError(f"{PREFIX}.phi: legs must be spread around the base (closest pair "
                                 f"{math.degrees(min(gaps)):.1f} deg apart), got {self.phi}")
        # an assemblable geometry: the home point straight below the base centre must be reachable
        import numpy as np
        from . import kinematics as kin
        try:
            kin.home_position(self)
        except ValueError as e:
            raise ParameterError(f"{PREFIX}: unassemblable geometry: {e}") from None
        code, *_ = kin.workspace_check(self, np.array([self.home]))
        if code[0] != 0:
            raise ParameterError(f"{PREFIX}.home: {list(self.home)} m is not a usable point "
                                 f"({kin.REASONS[code[0]]})")
        return self

    def to_ros_dict(self) -> dict[str, Any]:
        """Flat ``robot.<key>`` -> value dict, for declaring ROS parameters."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f"{PREFIX}.{f.name}"] = list(v) if isinstance(v, tuple) else v
        return out


def _flatten(m: Mapping[str, Any], prefix: str = ""):
    for k, v in m.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from _flatten(v, key + ".")
        else:
            yield key, v


def robot_section(doc: Any, source: str) -> Mapping[str, Any]:
    """Return the ``robot`` mapping from a ROS 2 parameter file document."""
    if not isinstance(doc, Mapping):
        raise ParameterError(f"{source}: expected '<node>: ros__parameters: robot: ...' at the top level")
    for node, sect in doc.items():
        if isinstance(sect, Mapping) and isinstance(sect.get("ros__parameters"), Mapping):
            rp = sect["ros__parameters"]
            if isinstance(rp.get(PREFIX), Mapping):
                return rp[PREFIX]
            dotted = {k[len(PREFIX) + 1:]: v for k, v in rp.items() if k.startswith(PREFIX + ".")}
            if dotted:
                return dotted
    raise ParameterError(f"{source}: no '<node>: ros__parameters: {PREFIX}: ...' section found")
