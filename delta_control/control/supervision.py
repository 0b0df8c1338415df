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

from .admission import sample_index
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


class Supervisor:
    """The checks above, on one tick: '' or what the arm did wrong.  `ref`/`k`: the reference and
    its sample now (None in HOLD and STARTING: then `hold_q` and `hold_p`, the held point)."""

    def __init__(self, joint_names):
        self.names = joint_names
        self._slot = -1                  # the 1 kHz slot of the last Cartesian check

    def check(self, sv: SupervisionLimits, update_rate: int, slot: int, now: float, q, v, ref, held,
              stopping: bool, command_age, distance) -> str:
        """ref: the reference being played (TRACKING, STOPPING) or None; held: (q rad, p m or
        None) of the held point otherwise; command_age (s): how old the feedback the newest
        command answered is (None: not checked, STARTING); distance(q, p): m from the measured
        platform to p."""
        if ref is not None:
            k = sample_index(ref.t0, now, update_rate, ref.n)
            qr, pr = ref.q[k], (None if ref.p is None else ref.p[k])
        else:
            qr, pr = held
        w = STOP_WINDOW_FACTOR if stopping else 1.0
        fe = sv.following_error
        e0, e1, e2 = abs(qr[0] - q[0]), abs(qr[1] - q[1]), abs(qr[2] - q[2])
        if (fe[0] and e0 > w * fe[0]) or (fe[1] and e1 > w * fe[1]) or (fe[2] and e2 > w * fe[2]):
            j = next(j for j, e in enumerate((e0, e1, e2)) if fe[j] and e > w * fe[j])
            n = self.names[j]
            return (f"{n} following error {(e0, e1, e2)[j]:.4f} rad (supervision.{n}.following_error "
                    f"{w * fe[j]:g} rad)")
        vmax = w * sv.max_joint_speed
        if vmax and (abs(v[0]) > vmax or abs(v[1]) > vmax or abs(v[2]) > vmax):
            j = max(range(3), key=lambda i: abs(v[i]))
            return (f"{self.names[j]} at {v[j]:.2f} rad/s (supervision.max_joint_speed "
                    f"{sv.max_joint_speed:g} rad/s" + (", x2 during a stop)" if w > 1 else ")"))
        if sv.max_command_age and command_age is not None and command_age > w * sv.max_command_age + 1e-9:
            return (f"commands starved: the newest command answered feedback {1e3 * command_age:.1f} ms old "
                    f"(supervision.max_command_age {1e3 * sv.max_command_age:g} ms); the drives ran on a held torque")
        cf = sv.cartesian_following_error
        if cf and pr is not None and slot != self._slot:
            self._slot = slot
            d = distance(q, pr)
            if d > w * cf:
                return (f"platform {1e3 * d:.2f} mm from its desired point (supervision.cartesian."
                        f"following_error {1e3 * w * cf:g} mm)")
        return ""
