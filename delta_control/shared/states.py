"""The states the controller, the drives and the nodes talk in, in one place.

``ControllerState`` is what ``~/status`` lines start with and what ``~/state`` carries;
``DriveState`` is what the drives report on ``/delta/servo/drive_state`` (and what the simulated
drives are in); ``TrajectoryResult`` uses joint_trajectory_controller's result names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum


class ControllerState(StrEnum):
    """The controller's state; ``~/status`` lines start with it ("HOLD: ...")."""
    IDLE = "IDLE"             # not commanding, drives off
    STARTING = "STARTING"     # hold torque commanded, waiting for the drives to report enabled
    HOLD = "HOLD"             # holding the reference's last point
    TRACKING = "TRACKING"     # following a trajectory or goal
    STOPPING = "STOPPING"     # a controlled stop (category 1): to rest, then the drives off; then IDLE or FAULT
    FAULT = "FAULT"           # latched until activate resets it; drives commanded off


IDLE, STARTING, HOLD, TRACKING, STOPPING, FAULT = ControllerState
COMMANDING = (STARTING, HOLD, TRACKING, STOPPING)


class TrajectoryResult(StrEnum):
    """How a trajectory ended, with joint_trajectory_controller's result names
    (control_msgs/FollowJointTrajectory); set once the robot is at rest again."""
    SUCCESSFUL = "SUCCESSFUL"                              # the goal tolerances met within goal_time
    PATH_TOLERANCE_VIOLATED = "PATH_TOLERANCE_VIOLATED"    # aborted: stopped on the path, holding
    GOAL_TOLERANCE_VIOLATED = "GOAL_TOLERANCE_VIOLATED"    # not within the goal tolerances after goal_time
    CANCELED = "CANCELED"                                  # canceled by its sender: stopped on the path, holding


class DriveState(StrEnum):
    """What the drives are in and report (the servo's /delta/servo/drive_state)."""
    UNKNOWN = "unknown"            # (the controller's view before any report)
    DISABLED = "disabled"
    ENABLED = "enabled"
    STOPPING = "stopping"          # a quick stop of their own, then disabled
    FAULT = "fault"


@dataclass(frozen=True)
class DriveReport:
    """The drives' latest report as the controller sees it.  ``owned``: the drives take their
    commands from this controller's publisher (and from no other).  ``made``: the sim time the
    drives made it (over DDS a report can arrive seconds late: a reliable reader that lost a
    sample in a stall holds the newer ones until the writer's next heartbeat); inf for a report
    read from the drives in this process, which is always now's.  Not part of the comparison:
    two reports are the same when they say the same."""
    state: DriveState = DriveState.UNKNOWN
    reason: str = "no report from the drives yet"
    owned: bool = False
    brake_engaged: bool = True
    made: float = field(default=math.inf, compare=False)

    @property
    def ready(self) -> bool:
        return self.state == DriveState.ENABLED and self.owned

    def made_since(self, t: float) -> bool:
        """Made at sim time t or later (to the microsecond its sim_time_s is written to; a report
        from before is a servo period or more older)."""
        return self.made >= t - 1e-6

    def ready_since(self, t: float) -> bool:
        """Enabled for this controller, said by a report made at sim time t or later."""
        return self.ready and self.made_since(t)

    def describe(self) -> str:
        s = ("drives disabled, their quick stop under way" if self.state == DriveState.STOPPING
             else f"drives {self.state.value}")
        if self.reason:
            s += f" ({self.reason})"
        if self.state == DriveState.ENABLED and not self.owned:
            s += " and commanded by another publisher"
        return s
