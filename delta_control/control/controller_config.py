"""The controller core's configuration (defaults: the parameter table, control/controller_params.py).
The table checks each value's range; what the checks here add is for a config built in code
(tests, benchmarks, tools) without the table."""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from .controller_params import DEFAULTS as D
from .controller_params import CONTROLLER_PARAMS, gain_defaults
from .pid import PidGains
from .supervision import SupervisionLimits


class ControlMode(StrEnum):
    """What the controller commands: PID alone, PID + the 1 kHz dynamics feedforward (the
    paper's scheme), or computed torque (the model's M and h around the PID)."""
    PID = "pid"
    PID_FF = "pid_ff"
    COMPUTED_TORQUE = "computed_torque"




@dataclass(frozen=True)
class ControllerConfig:
    # defaults: the controller's parameter table (controller_params.py), the one source
    mode: ControlMode = ControlMode(D["mode"])
    update_rate: int = D["update_rate"]                     # Hz, PID
    dynamics_rate: int = D["dynamics_rate"]                 # Hz, feedforward / M, h
    gains: tuple = (PidGains(**gain_defaults()),) * 3
    torque_limit: float | None = None                       # N m, clamp on the total command; None = the drives' (robot.*)
    torque_margin: float = D["torque_margin"]               # predicted |tau_ff| must stay below margin * torque_limit
    feedback_timeout: float = D["feedback_timeout"]         # s without new feedback -> FAULT
    start_tolerance: float = D["start_tolerance"]           # m, trajectory start vs current reference position
    velocity_tolerance: float = D["velocity_tolerance"]     # m/s, trajectory start vs current reference velocity
    auto_approach: bool = D["auto_approach"]                # from HOLD: prepend a jerk-limited move to a far start
    max_cartesian_velocity: float = D["max_cartesian_velocity"]          # m/s
    max_cartesian_acceleration: float = D["max_cartesian_acceleration"]  # m/s^2
    approach_velocity: float = D["goal.max_velocity"]       # m/s, ~/goal and approach moves
    approach_acceleration: float = D["goal.max_acceleration"]  # m/s^2
    approach_jerk: float = D["goal.max_jerk"]               # m/s^3
    max_duration: float = D["max_duration"]                 # s, longest trajectory accepted (memory: 5 kHz samples)
    # execution constraints (joint_trajectory_controller's constraints.*; 0 = not checked)
    stopped_velocity_tolerance: float = D["constraints.stopped_velocity_tolerance"]  # rad/s (m/s for a Cartesian end)
    goal_time: float = D["constraints.goal_time"]           # s after the end to reach the goal tolerances (0 = no limit)
    joint_trajectory_tolerance: tuple = (D["constraints.{joint}.trajectory"],) * 3   # rad, |q_ref - q| while tracking
    joint_goal_tolerance: tuple = (D["constraints.{joint}.goal"],) * 3               # rad, at the end
    cartesian_trajectory_tolerance: float = D["constraints.cartesian.trajectory"]    # m, platform vs path
    cartesian_goal_tolerance: float = D["constraints.cartesian.goal"]                # m, at the end
    allow_nonzero_velocity_at_trajectory_end: bool = D["allow_nonzero_velocity_at_trajectory_end"]
    drive_enable_timeout: float = D["drive_enable_timeout"]  # s (controller time) for the drives to report enabled
    retreat_margin: float = 0.010         # m past the first usable point when retreating into the workspace (internal)
    ff_interpolation: bool = D["ff_interpolation"]          # pid_ff: interpolate tau_ff between 1 kHz updates
    # per-joint limits (ros2_control joint_limits.<joint>.*); None = the robot parameters' values
    max_joint_velocity: tuple | None = None       # rad/s
    max_joint_acceleration: tuple | None = None   # rad/s^2
    max_joint_effort: tuple | None = None         # N m
    supervision: SupervisionLimits = SupervisionLimits()   # what the arm may do in every commanding state

    def __post_init__(self):
        """Each field against its parameter's entry in the table (the one place a range is
        written); what spans fields: the rates."""
        by_name = {p.name: p for p in CONTROLLER_PARAMS}
        for field_name, key in _TABLE_KEYS.items():
            v = getattr(self, field_name)
            if isinstance(v, tuple):
                if len(v) != 3:
                    raise ValueError(f"{field_name}: one value per joint (3), got {v}")
                for x in v:
                    by_name[key].check(x, field_name)
            else:
                by_name[key].check(v, field_name)
        object.__setattr__(self, "mode", ControlMode(self.mode))     # a str from a parameter file
        if self.update_rate % self.dynamics_rate:
            raise ValueError(f"dynamics_rate {self.dynamics_rate} Hz must divide update_rate {self.update_rate} Hz")
        if self.torque_limit is not None and not (math.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"torque_limit: must be finite and > 0, got {self.torque_limit}")
        if not (math.isfinite(self.retreat_margin) and self.retreat_margin > 0):
            raise ValueError(f"retreat_margin: must be finite and > 0, got {self.retreat_margin}")
        if len(self.gains) != 3:
            raise ValueError("gains: need one set per joint (3)")

    @property
    def dt(self) -> float:
        return 1.0 / self.update_rate

    @property
    def decimation(self) -> int:
        return self.update_rate // self.dynamics_rate


# ControllerConfig's fields that are parameters -> their names in the table
_TABLE_KEYS = {
    "mode": "mode", "update_rate": "update_rate", "dynamics_rate": "dynamics_rate",
    "torque_margin": "torque_margin", "feedback_timeout": "feedback_timeout", "start_tolerance": "start_tolerance",
    "velocity_tolerance": "velocity_tolerance", "auto_approach": "auto_approach",
    "max_cartesian_velocity": "max_cartesian_velocity", "max_cartesian_acceleration": "max_cartesian_acceleration",
    "approach_velocity": "goal.max_velocity", "approach_acceleration": "goal.max_acceleration",
    "approach_jerk": "goal.max_jerk", "max_duration": "max_duration",
    "stopped_velocity_tolerance": "constraints.stopped_velocity_tolerance", "goal_time": "constraints.goal_time",
    "joint_trajectory_tolerance": "constraints.{joint}.trajectory", "joint_goal_tolerance": "constraints.{joint}.goal",
    "cartesian_trajectory_tolerance": "constraints.cartesian.trajectory",
    "cartesian_goal_tolerance": "constraints.cartesian.goal",
    "allow_nonzero_velocity_at_trajectory_end": "allow_nonzero_velocity_at_trajectory_end",
    "drive_enable_timeout": "drive_enable_timeout", "ff_interpolation": "ff_interpolation",
}
