"""Which PID gains the 5 kHz loop can hold stably on this arm (plain Python + numpy, no ROS).

One joint as the loop sees it, linearised (the clamps not active): the arm is an inertia J
(kg m^2) driven by the applied torque a held over each period T (zero-order hold); the drive's
current loop lags its command first-order (``current_lag``); its velocity estimate is the
encoder difference through a first-order filter (``velocity_filter``); the PID of pid.py
(derivative on the filtered measured rate through ``d_filter``, integral of the error); and the
command acts ``delay`` periods after the feedback it answers (realtime: 1, the servo latches the
answer at the next period; lockstep: 0).  One period maps the state
x = [theta, omega, a, pending command, v_est, v_filtered, integral] linearly, x' = A x; the loop
is stable when the spectral radius of A is below 1.  The coupled arm's modes span the
eigenvalues of M(theta) over the workspace (0.022-0.18 kg m^2 with the shipped robot): gains are
accepted only if every mode in that range is stable with the realtime delay.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .pid import PidGains

# the drives' data (config/servo.yaml drive.current_lag, drive.velocity_filter; test_params holds them equal)
DRIVE_CURRENT_LAG = 0.00025      # s
DRIVE_VELOCITY_FILTER = 0.0001   # s
STABILITY_MARGIN = 1e-4          # the spectral radius must stay below 1 - this


def period_map(g: PidGains, J: float, dt: float, delay: int = 1, current_lag: float = DRIVE_CURRENT_LAG,
               velocity_filter: float = DRIVE_VELOCITY_FILTER) -> np.ndarray:
    """A (7 x 7): one period of the linearised joint loop (see the module text)."""
    al = 1.0 - math.exp(-dt / current_lag) if current_lag > 0 else 1.0
    be = 1.0 - math.exp(-dt / velocity_filter) if velocity_filter > 0 else 1.0
    ad = 1.0 - math.exp(-dt / g.d_filter) if g.d_filter > 0 else 1.0

    def step(x):
        th, om, a, c, ve, vf, i = x
        # the controller answers the feedback of this instant (theta, v_est)
        vf_n = vf + ad * (ve - vf)
        e = -th
        i_n = i + g.i * e * dt
        u = g.p * e - g.d * vf_n + i_n
        cmd = u if delay == 0 else c        # realtime: the previous answer acts in this period
        a_n = a + al * (cmd - a)
        th_n = th + om * dt + a_n * dt * dt / (2.0 * J)
        om_n = om + a_n * dt / J
        ve_n = ve + be * ((th_n - th) / dt - ve)
        return np.array([th_n, om_n, a_n, u, ve_n, vf_n, i_n])

    return np.column_stack([step(col) for col in np.eye(7)])


def spectral_radius(g: PidGains, J: float, dt: float, delay: int = 1) -> float:
    A = period_map(g, J, dt, delay)
    if g.i == 0:                 # no integral action: its state never moves and acts on nothing
        A = A[:6, :6]
    return float(np.abs(np.linalg.eigvals(A)).max())


def unstable_gain(g: PidGains, inertias, dt: float, delay: int = 1) -> str:
    """'' if the loop is stable for every inertia given (kg m^2), else what is unstable."""
    for J in inertias:
        r = spectral_radius(g, J, dt, delay)
        if not r < 1.0 - STABILITY_MARGIN:
            return (f"the {1 / dt:.0f} Hz loop would be unstable on a joint mode of inertia {J:.4f} kg m^2 "
                    f"(spectral radius {r:.4f} >= 1; see control/stability.py)")
    return ""


def largest_stable(g: PidGains, key: str, inertias, dt: float, delay: int = 1, hi: float = 1e7) -> float:
    """The largest value of gain `key` (others as in g) for which the loop is stable (bisection)."""
    from dataclasses import replace
    lo = 0.0
    if not unstable_gain(replace(g, **{key: hi}), inertias, dt, delay):
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if unstable_gain(replace(g, **{key: mid}), inertias, dt, delay):
            hi = mid
        else:
            lo = mid
    return lo


def joint_inertias(robot, n: int = 7) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of M(theta) over a grid of the usable workspace (kg m^2)."""
    P = robot.params
    lo, hi = math.inf, 0.0
    z0 = P.home[2]
    for x in np.linspace(-0.2, 0.2, n):
        for y in np.linspace(-0.2, 0.2, n):
            for z in (z0 - 0.1, z0, z0 + 0.1):
                p = np.array([x, y, z])
                if robot.workspace_check(p)[0]:
                    continue
                w = np.linalg.eigvalsh(robot.mass_matrix(robot.inverse_kinematics(p)))
                lo, hi = min(lo, float(w[0])), max(hi, float(w[-1]))
    return lo, hi


@functools.lru_cache(maxsize=8)
def inertias_of(params) -> tuple[float, float]:
    """joint_inertias for a DeltaParams (cached: the payload changes them)."""
    from ..model.robot import DeltaRobot
    return joint_inertias(DeltaRobot(params))
