"""The controller core's configuration (defaults: the parameter table, control/controller_params.py).
The table checks each value's range; what the checks here add is for a config built in code
(tests, benchmarks, tools) without the table."""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from .controller_params import DEFAULTS as D
from .controller_params import MODES, gain_defaults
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
        if self.mode not in MODES:
            raise ValueError(f"mode: one of {MODES}, got {self.mode!r}")
        object.__setattr__(self, "mode", ControlMode(self.mode))     # a str from a parameter file
        if not (isinstance(self.update_rate, int) and isinstance(self.dynamics_rate, int)
                and self.update_rate > 0 and self.dynamics_rate > 0):
            raise ValueError(f"update_rate/dynamics_rate: positive integers (Hz), got "
                             f"{self.update_rate!r}/{self.dynamics_rate!r}")
        if self.update_rate % self.dynamics_rate:
            raise ValueError(f"dynamics_rate {self.dynamics_rate} Hz must divide update_rate {self.update_rate} Hz")
        if self.torque_limit is not None and not (math.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"torque_limit: must be finite and > 0, got {self.torque_limit}")
        for k in ("feedback_timeout", "start_tolerance", "velocity_tolerance",
                  "max_cartesian_velocity", "max_cartesian_acceleration", "approach_velocity",
                  "approach_acceleration", "approach_jerk", "max_duration", "stopped_velocity_tolerance",
                  "drive_enable_timeout", "retreat_margin"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be finite and > 0, got {v}")
        for k in ("goal_time", "cartesian_trajectory_tolerance", "cartesian_goal_tolerance"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k}: must be finite and >= 0, got {v}")
        for k in ("joint_trajectory_tolerance", "joint_goal_tolerance"):
            v = getattr(self, k)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ValueError(f"{k}: 3 finite values >= 0 (rad), got {v}")
        if not 0 < self.torque_margin <= 1:
            raise ValueError(f"torque_margin: in (0, 1], got {self.torque_margin}")
        if len(self.gains) != 3:
            raise ValueError("gains: need one set per joint (3)")

    @property
    def dt(self) -> float:
        return 1.0 / self.update_rate

    @property
    def decimation(self) -> int:
        return self.update_rate // self.dynamics_rate
