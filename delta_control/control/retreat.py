"""Enabled outside the usable workspace (plain Python, no ROS): is the held point usable, and if
not, the move back into the workspace that starts once the drives confirm.  The move is
validated by admission.py like any target, except that its first samples may lie outside."""
from __future__ import annotations

import math

import numpy as np

from ..model import kinematics as kin
from .admission import Admission, Reference, ReferenceSnapshot, TrajectoryRejected
from .trajectory import ruckig_move


def retreat(adm: Admission, snap: ReferenceSnapshot, p0: np.ndarray, now: float) -> Reference:
    """A jerk-limited move (goal limits) from the measured point p0 (m), at rest, along the line
    to home to the first usable point plus retreat_margin."""
    P, c = adm.P, adm.cfg
    home = np.array(P.home)
    d = float(np.linalg.norm(home - p0))
    s = np.linspace(0.0, 1.0, max(2, int(d / 5e-4) + 1))
    pts = p0 + s[:, None] * (home - p0)
    code, *_ = kin.workspace_check(P, pts)
    good = np.flatnonzero(code == 0)
    if not len(good):
        raise TrajectoryRejected("no usable point on the line to home")
    target = pts[min(len(pts) - 1, good[0] + int(math.ceil(c.retreat_margin / max(d, 1e-9) * (len(pts) - 1))))]
    mv = ruckig_move(p0, np.zeros(3), np.zeros(3), target, c.approach_velocity, c.approach_acceleration,
                     c.approach_jerk, rate_hz=c.dynamics_rate)
    ref = adm.cartesian(snap, mv.t_pts, mv.p, mv.v, mv.a, now, "retreat into the usable workspace",
                        allow_prefix=False, unusable_start_ok=True)
    ref.retreat_distance = float(np.linalg.norm(target - p0))
    return ref


def holding_point(adm: Admission, snap: ReferenceSnapshot, q, now: float) -> tuple[str, Reference | None, str]:
    """Is the held position q (rad) in the usable workspace?  ('', None, '') if it is, else
    (why not, the retreat move or None, a log line when there is none)."""
    try:
        p = np.array(adm.robot.fast.fk(*q))
    except kin.WorkspaceError as e:
        return str(e), None, ""
    code, reason = adm.robot.workspace_check(p)
    if not code:
        return "", None, ""
    try:
        return reason, retreat(adm, snap, p, now), ""
    except TrajectoryRejected as e:
        return f"{reason}; no retreat move: {e}", None, f"no retreat move from {np.round(p, 4).tolist()} m: {e}"
