"""What the controller watches in every commanding state, and how it stops (plain Python, no ROS).

Supervision (checked every PID tick while STARTING, HOLD, TRACKING and STOPPING):
  * following error per joint: |q_ref - q| > ``supervision.<joint>.following_error`` (CiA 402's
    following error window), and the platform's distance from the desired point at the dynamics
    rate > ``supervision.cartesian.following_error``;
  * joint speed: |q_dot| > ``supervision.max_joint_speed``;
  * command age: the newest command the controller sent answers feedback older than
    ``supervision.max_command_age`` (25 ms: the loop was starved and the drives ran that long on
    held or stale torques; shorter hiccups the paced sim absorbs, and a hardware-like servo's
    drives time out after their own 5 ms).
Crossing one is a FAULT whose feedback is still trustworthy: a controlled stop (IEC 60204-1 stop
category 1) first, then the drives off.  During the stop the window is twice as wide; crossing
that, or a stop that outlasts its bound, cuts the torque (category 0: the drives' quick stop).

Stops: a trajectory that is running stops on its path (path_stop.py); otherwise every joint
ramps its measured speed to zero at ``STOP_DECELERATION_SHARE`` of its acceleration limit
(:func:`ramp_to_rest`).  At rest (|q_dot| < REST_SPEED, or STOP_SETTLE after the ramp) the
controller asks for the drives off while still holding, and the stop ends when they report it.
Bound on a stop: its ramp + STOP_SETTLE + DRIVES_OFF_WAIT.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controller_params import DEFAULTS as D

STOP_DECELERATION_SHARE = 0.5   # of each joint's acceleration limit (the drives keep torque for gravity)
REST_SPEED = 0.05               # rad/s: at rest after a stop (encoder velocity noise ~0.01 rad/s)
STOP_SETTLE = 0.1               # s after the ramp's end to come to rest, at most
DRIVES_OFF_WAIT = 0.25          # s for the drives to report off once asked, at most
STOP_WINDOW_FACTOR = 2.0        # the following-error window during a stop


@dataclass(frozen=True)
class SupervisionLimits:
    """0 switches a check off.  Defaults: the controller's parameter table (the one source)."""
    following_error: tuple = (D["supervision.{joint}.following_error"],) * 3          # rad per joint
    cartesian_following_error: float = D["supervision.cartesian.following_error"]     # m
    max_joint_speed: float = D["supervision.max_joint_speed"]                         # rad/s
    max_command_age: float = D["supervision.max_command_age"]                         # s

    def __post_init__(self):
        if len(self.following_error) != 3 or not all(math.isfinite(x) and x >= 0 for x in self.following_error):
            raise ValueError(f"supervision following_error: 3 finite values >= 0 (rad), got {self.following_error}")
        for k in ("cartesian_following_error", "max_joint_speed", "max_command_age"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"supervision {k}: must be finite and >= 0, got {v}")


def ramp_to_rest(q0, v0, decel, rate: int):
    """Per joint: the measured speed v0 (rad/s) ramped to zero at decel (rad/s^2, per joint) from
    q0 (rad), sampled at `rate` Hz; (q, qd, qdd) arrays (n, 3), n >= 2, at rest at the end."""
    q0, v0, a = (np.asarray(x, dtype=float) for x in (q0, v0, decel))
    t_stop = np.abs(v0) / a
    n = max(2, int(math.ceil(t_stop.max() * rate)) + 2)
    t = np.minimum(np.arange(n)[:, None] / rate, t_stop[None, :])
    s = np.sign(v0)[None, :]
    q = q0 + v0 * t - 0.5 * s * a * t * t
    qd = v0 - s * a * t
    qdd = np.where(t < t_stop[None, :], -s * a, 0.0)
    qd[-1] = 0.0
    return q, qd, qdd
