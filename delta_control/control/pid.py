"""Discrete per-joint PID for the 5 kHz loop (plain floats; 3 joints).

u = kp e + ki * integral(e) + kd (v_ref - v_meas_f)

* e = q_ref - q_meas (rad).  The derivative acts on the MEASUREMENT: v_meas_f is the measured
  joint rate through a first-order low-pass (time constant ``d_filter`` s), and v_ref is the
  reference trajectory's own rate (0 for a set point), so a set-point step gives no derivative
  kick.
* Anti-windup: the integral is clamped to +-``i_clamp`` (N m of integral action) and frozen while
  the output is saturated in the direction the error would push it (conditional integration).
* Output clamped to +-``u_clamp`` (N m).
* Bumpless start: :meth:`reset` seeds the filter with the measured rate and the integral with a
  chosen torque (e.g. the torque the drives already apply), so enabling gives no jump.
Units: rad, rad/s, N m, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PidGains:
    p: float            # N m / rad
    i: float            # N m / (rad s)
    d: float            # N m s / rad
    i_clamp: float      # N m, bound on the integral term's contribution
    u_clamp: float      # N m, bound on the PID output
    d_filter: float     # s, time constant of the derivative's measurement filter (0 = none)

    def __post_init__(self):
        for k in ("p", "i", "d", "i_clamp", "u_clamp", "d_filter"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"gains.{k}: must be finite and >= 0, got {v}")


class JointPID:
    """Three independent PIDs sharing one sample time dt (s)."""

    __slots__ = ("g", "dt", "integ", "vf", "alpha", "u")

    def __init__(self, gains: tuple[PidGains, PidGains, PidGains], dt: float):
        if len(gains) != 3:
            raise ValueError("need gains for 3 joints")
        self.g, self.dt = tuple(gains), dt
        self.alpha = tuple((1.0 - math.exp(-dt / g.d_filter)) if g.d_filter > 0 else 1.0 for g in gains)
        self.integ = [0.0, 0.0, 0.0]       # N m: the integral term's current contribution
        self.vf = [0.0, 0.0, 0.0]
        self.u = [0.0, 0.0, 0.0]

    def set_gains(self, gains: tuple[PidGains, PidGains, PidGains]) -> None:
        """New gains between two ticks, bumpless: the integral is kept as the torque it already
        contributes (clamped to the new i_clamp), so the output changes only by what the new P and
        D gains themselves mean for the present error."""
        if len(gains) != 3:
            raise ValueError("need gains for 3 joints")
        self.g = tuple(gains)
        self.alpha = tuple((1.0 - math.exp(-self.dt / g.d_filter)) if g.d_filter > 0 else 1.0 for g in gains)
        self.integ = [max(-g.i_clamp, min(g.i_clamp, x)) for g, x in zip(self.g, self.integ)]

    @property
    def integral_peak(self) -> float:
        """N m, the largest integral term of the three joints (a sustained one means the model's
        gravity or inertia is off, e.g. the payload)."""
        return max(abs(x) for x in self.integ)

    def reset(self, v_meas=(0.0, 0.0, 0.0), integral=(0.0, 0.0, 0.0)) -> None:
        """Bumpless (re)start: filter state = measured rate, integral = given torque (clamped)."""
        self.vf = [float(v) for v in v_meas]
        self.integ = [max(-g.i_clamp, min(g.i_clamp, float(x))) for g, x in zip(self.g, integral)]
        self.u = [0.0, 0.0, 0.0]

    def update(self, q_ref, v_ref, q, v):
        """One tick: returns the three PID torques (N m)."""
        out = [0.0, 0.0, 0.0]
        dt = self.dt
        for j in range(3):
            g = self.g[j]
            e = q_ref[j] - q[j]
            vf = self.vf[j] + self.alpha[j] * (v[j] - self.vf[j])
            self.vf[j] = vf
            ui = self.integ[j]
            u_pd = g.p * e + g.d * (v_ref[j] - vf)
            u = u_pd + ui
            lim = g.u_clamp
            # conditional integration: no integrating further into a saturated output
            if not ((u >= lim and e > 0) or (u <= -lim and e < 0)):
                ui += g.i * e * dt
                ui = max(-g.i_clamp, min(g.i_clamp, ui))
                self.integ[j] = ui
                u = u_pd + ui
            out[j] = max(-lim, min(lim, u))
        self.u = out
        return out
