"""A smooth stop on a validated path (no ROS): the reference slows down along the path it was
following instead of leaving it, as an industrial robot's path-maintaining stop does.  Used when
a path tolerance is violated (``constraints.*.trajectory``): the robot is not where it should be,
and the least surprising thing to do is to stop where it was meant to go, at rest.

The reference keeps its path Q(u) and gets a new timing u(t).  Let sigma(u) be the path's speed
normalised by the deceleration allowed, max(|Q_j'(u)| / a_j, |P'(u)| / a_cart) (seconds to stop
at that deceleration).  The stop makes the normalised speed fall smoothly from sigma_0:

    sigma(u(t)) u_dot(t) = sigma_0 (1 - 3 tau^2 + 2 tau^3),   tau = t / T,   T = 1.5 sigma_0

(u_dot <= 1: never faster than the path), so the speed falls with a continuous acceleration whose
peak is the allowed deceleration, whatever the path itself was about to do.  Then

    q = Q(u),   q_dot = Q'(u) u_dot,   q_ddot = Q''(u) u_dot^2 + Q'(u) u_ddot

and likewise for the platform point.  A stop that would run past the path's end stops at its
end, which the path reaches at rest.
"""
from __future__ import annotations

import math

import numpy as np

MIN_STOP_TIME = 0.010          # s, even from (near) rest: a gentle settle, not a step


def stop_on_path(q, qd, qdd, p, pd, pdd, k: int, rate: float, joint_decel, cart_decel: float):
    """The stop from sample k of a reference sampled at `rate` (Hz): arrays (q, qd, qdd, p, pd,
    pdd) at that rate, p* None for a joint reference; joint_decel rad/s^2 (3,), cart_decel
    m/s^2.  Returns the stop's arrays, sampled at `rate` (first sample = sample k)."""
    n = len(q)
    k = min(max(int(k), 0), n - 1)
    sig = np.max(np.abs(qd) / np.asarray(joint_decel, float), axis=1)
    if pd is not None:
        sig = np.maximum(sig, np.linalg.norm(pd, axis=1) / cart_decel)
    s0 = float(sig[k])
    T = max(MIN_STOP_TIME, 1.5 * s0)
    m = max(1, int(math.ceil(T * rate)))
    T, dt = m / rate, 1.0 / rate
    sig_l = sig.tolist()
    u = float(k)                                # path time, in samples
    us, uds = [u], [1.0]
    for j in range(1, m + 1):                   # u_dot from the normalised speed wanted (floats: ~1 us a step)
        tau = j / m
        want = s0 * (1.0 - 3.0 * tau * tau + 2.0 * tau ** 3)
        i = min(int(u), n - 2) if n > 1 else 0
        w = u - i
        s_here = sig_l[i] * (1.0 - w) + sig_l[min(i + 1, n - 1)] * w
        ud = 1.0 if s_here <= want else want / s_here
        u = min(u + 0.5 * (ud + uds[-1]) * dt * rate, n - 1.0)
        us.append(u)
        uds.append(ud if u < n - 1 else 0.0)
    u, ud = np.array(us), np.array(uds)
    ud[-1] = 0.0
    udd = np.gradient(ud, dt)
    if n < 2:
        i, w = np.zeros(m + 1, int), np.zeros(m + 1)
        hi = i
    else:
        i = np.minimum(np.floor(u).astype(int), n - 2)
        w = u - i
        hi = i + 1

    def at(X):
        return X[i] * (1.0 - w)[:, None] + X[hi] * w[:, None]

    def scaled(X, Xd, Xdd):
        Xd_u = at(Xd)
        return at(X), Xd_u * ud[:, None], at(Xdd) * (ud ** 2)[:, None] + Xd_u * udd[:, None]

    Q, QD, QDD = scaled(q, qd, qdd)
    if p is None:
        return Q, QD, QDD, None, None, None
    Pp, PD, PDD = scaled(p, pd, pdd)
    return Q, QD, QDD, Pp, PD, PDD


def stop_reference(ref, k: int, now: float, cfg, joint_decel, epoch: int, why: str):
    """The Reference that stops `ref` on its path from sample k, starting at `now` (planned on
    the loop thread: 0.8 ms for a stop from the 7 m/s line, 600 samples, once per abort)."""
    from .admission import Reference
    q, qd, qdd, p, pd, pdd = stop_on_path(ref.q, ref.qd, ref.qdd, ref.p, ref.pd, ref.pdd, k, cfg.update_rate,
                                          joint_decel, cfg.max_cartesian_acceleration / math.sqrt(3))
    return Reference(now, q, qd, qdd, p, pd, pdd, label=f"stop on the path of {ref.label}", peak_tau=ref.peak_tau,
                     after_tracking=True, epoch=epoch, stop_reason=why, tag=ref.tag)
