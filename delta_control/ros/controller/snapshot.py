"""What the controller's loop publishes for the other threads to read: one immutable
:class:`ControllerSnapshot`, replaced whenever the state, the reference or a result changes, and
the :class:`Latest` sample of every tick.  The executor reads these and nothing else of the loop
(targets, goals, parameter changes, drive and lifecycle operations go the other way, posted)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from ...control.admission import ReferenceSnapshot
from ...shared.states import DriveReport


@dataclass(frozen=True)
class ControllerSnapshot:
    """The controller at one instant of the loop (frozen; a new one on every change)."""
    state: str
    reason: str
    epoch: int
    result: str | None              # the last trajectory's TrajectoryResult, None while one runs
    result_tag: object              # whose result it is (an action goal's id)
    ref_tag: object                 # the running reference's tag (None: none, or not a goal's)
    ref_label: str
    pending_tag: object             # the tag of the reference waiting for its start
    drives: DriveReport
    reference: ReferenceSnapshot    # what admission validates against
    admission: object               # the Admission of the configuration in force (pure functions)
    cfg: object                     # the ControllerConfig in force
    shell: object                   # the NodeSettings in force
    robot: object                   # the DeltaRobot in force (its payload)
    accepted: int
    rejected: int                   # refused when they were to start (the executor counts its own)
    aborted: int
    goals_reached: int
    goals_missed: int


class Latest(NamedTuple):
    """The newest tick: controller (sim) time, the measured joints, the wall time the feedback
    came, the commanded reference and torque."""
    now: float
    q: tuple
    v: tuple
    wall: float                     # monotonic time of the feedback
    q_des: tuple | None
    v_des: tuple | None
    a_des: tuple                    # rad/s^2, the reference's acceleration (0 while holding)
    tau: tuple
    integral_peak: float            # N m, the PID integral's largest (model-mismatch notice)
