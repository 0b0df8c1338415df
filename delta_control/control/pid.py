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

The tick is one kernel, :func:`pid3` (plain Python that numba compiles: shared/jit.py); where
numba does not run, the same function runs in Python (the reference: test_control.py holds the
two within 1e-12).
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


def pid3(G, S, qr0, qr1, qr2, vr0, vr1, vr2, q0, q1, q2, v0, v1, v2, dt):
    """One tick of the three PIDs: the torques (N m).  G: the gains by row - p, i, d, i_clamp,
    u_clamp, alpha (the derivative filter's coefficient) - a column per joint; S: the state by
    row - filtered rate, integral - updated in place."""
    qr, vr, q, v = (qr0, qr1, qr2), (vr0, vr1, vr2), (q0, q1, q2), (v0, v1, v2)
    vf_, ig = S[0], S[1]
    out0 = out1 = out2 = 0.0
    for j in range(3):
        e = qr[j] - q[j]
        vf = vf_[j] + G[5][j] * (v[j] - vf_[j])
        vf_[j] = vf
        ui = ig[j]
        u_pd = G[0][j] * e + G[2][j] * (vr[j] - vf)
        u = u_pd + ui
        lim = G[4][j]
        # conditional integration: no integrating further into a saturated output
        if not ((u >= lim and e > 0) or (u <= -lim and e < 0)):
            ui += G[1][j] * e * dt
            ui = max(-G[3][j], min(G[3][j], ui))
            ig[j] = ui
            u = u_pd + ui
        u = max(-lim, min(lim, u))
        if j == 0:
            out0 = u
        elif j == 1:
            out1 = u
        else:
            out2 = u
    return out0, out1, out2


_kernel = None                   # (pid3 compiled, or pid3 itself; why)


def kernel():
    """pid3 compiled once per process where numba runs, else pid3 (and the line that says which)."""
    global _kernel
    if _kernel is None:
        import numpy as np

        from ..shared.jit import compile_kernel
        k, why = compile_kernel(pid3, np.zeros((6, 3)), np.zeros((2, 3)), *([0.0] * 13))
        _kernel = (k, why if k is not pid3 else f"{why}: the PID runs on its Python path")
    return _kernel


def status() -> str:
    return kernel()[1]


class JointPID:
    """Three independent PIDs sharing one sample time dt (s); each tick is :func:`pid3`."""

    __slots__ = ("g", "dt", "alpha", "u", "_k", "_G", "_S")

    def __init__(self, gains: tuple[PidGains, PidGains, PidGains], dt: float, compiled: bool = True):
        """compiled=False: the Python path (the reference) whatever numba can do."""
        if len(gains) != 3:
            raise ValueError("need gains for 3 joints")
        self._k = kernel()[0] if compiled else pid3
        if self._k is pid3:          # plain lists: what CPython indexes fastest
            self._S = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        else:
            import numpy as np
            self._S = np.zeros((2, 3))
        self.dt = dt
        self._set(gains)
        self.u = [0.0, 0.0, 0.0]

    @property
    def compiled(self) -> bool:
        return self._k is not pid3

    def _set(self, gains) -> None:
        self.g = tuple(gains)
        self.alpha = tuple((1.0 - math.exp(-self.dt / g.d_filter)) if g.d_filter > 0 else 1.0 for g in gains)
        rows = [[float(getattr(g, k)) for g in self.g] for k in ("p", "i", "d", "i_clamp", "u_clamp")]
        rows.append(list(self.alpha))
        if self._k is pid3:
            self._G = tuple(tuple(r) for r in rows)
        else:
            import numpy as np
            self._G = np.array(rows, dtype=np.float64)

    # the state (N m: the integral term's current contribution; rad/s: the filtered rate): rows of _S
    def _row(self, i: int) -> list:
        r = self._S[i]
        return list(r) if isinstance(r, list) else r.tolist()      # a fresh list of floats

    def _put(self, i: int, values) -> None:
        r = self._S[i]
        for j in range(3):
            r[j] = float(values[j])

    integ = property(lambda self: self._row(1), lambda self, v: self._put(1, v))
    vf = property(lambda self: self._row(0), lambda self, v: self._put(0, v))

    def set_gains(self, gains: tuple[PidGains, PidGains, PidGains]) -> None:
        """New gains between two ticks, bumpless: the integral is kept as the torque it already
        contributes (clamped to the new i_clamp), so the output changes only by what the new P and
        D gains themselves mean for the present error."""
        if len(gains) != 3:
            raise ValueError("need gains for 3 joints")
        self._set(gains)
        self.integ = [max(-g.i_clamp, min(g.i_clamp, x)) for g, x in zip(self.g, self.integ)]

    @property
    def integral_peak(self) -> float:
        """N m, the largest integral term of the three joints (a sustained one means the model's
        gravity or inertia is off, e.g. the payload)."""
        i0, i1, i2 = self._row(1)
        return max(abs(i0), abs(i1), abs(i2))

    def reset(self, v_meas=(0.0, 0.0, 0.0), integral=(0.0, 0.0, 0.0)) -> None:
        """Bumpless (re)start: filter state = measured rate, integral = given torque (clamped)."""
        self.vf = [float(v) for v in v_meas]
        self.integ = [max(-g.i_clamp, min(g.i_clamp, float(x))) for g, x in zip(self.g, integral)]
        self.u = [0.0, 0.0, 0.0]

    def update(self, q_ref, v_ref, q, v):
        """One tick: returns the three PID torques (N m)."""
        out = list(self._k(self._G, self._S, q_ref[0], q_ref[1], q_ref[2], v_ref[0], v_ref[1], v_ref[2],
                           q[0], q[1], q[2], v[0], v[1], v[2], self.dt))
        self.u = out
        return out


if __name__ == "__main__":       # make venv: compile into the cache now
    print(f"[pid] {status()}")
