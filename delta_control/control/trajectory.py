"""Cartesian trajectory generators for the platform point (plain numpy, no ROS).

A trajectory is an object with ``duration`` (s) and ``sample(t) -> (p, v, a)`` taking an array
of times (s) and returning (N, 3) arrays in m, m/s, m/s^2 (base frame, z down).  Times outside
[0, duration] clamp to the end points (at rest).

Motion laws along a path of length L:
  * :class:`Trapezoid` - the paper's law (Fig. 4): v_max, a_max, infinite jerk at the switches;
  * :class:`SCurve`    - jerk-limited 7-segment law (v, a, j limits), rest to rest.
Paths: straight lines, and arc-length parametrised polylines with circular corner blends
(pick-and-place gates), circles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


# ------------------------------------------------------------------ 1-D motion laws
class Profile:
    """s(t) from 0 to length, rest to rest.  sample(t) -> (s, s_dot, s_ddot)."""

    length: float
    duration: float

    def sample(self, t):
        raise NotImplementedError


@dataclass
class Trapezoid(Profile):
    """Trapezoidal velocity law: accelerate at a_max to v_peak <= v_max, cruise, decelerate."""

    length: float
    v_max: float
    a_max: float

    def __post_init__(self):
        if not (self.length >= 0 and self.v_max > 0 and self.a_max > 0):
            raise ValueError(f"Trapezoid needs length >= 0, v_max > 0, a_max > 0; got {self}")
        self.v_peak = min(self.v_max, math.sqrt(self.length * self.a_max))
        self.t_acc = self.v_peak / self.a_max
        d_acc = 0.5 * self.a_max * self.t_acc ** 2
        self.t_cruise = (self.length - 2 * d_acc) / self.v_peak if self.v_peak > 0 else 0.0
        self.duration = 2 * self.t_acc + self.t_cruise
        self.switch_times = (self.t_acc, self.t_acc + self.t_cruise, self.duration)

    def sample(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        A, V, ta, tc, T = self.a_max, self.v_peak, self.t_acc, self.t_cruise, self.duration
        s = np.empty_like(t); sd = np.empty_like(t); sdd = np.empty_like(t)
        m1 = t < ta
        m3 = t > ta + tc
        m2 = ~(m1 | m3)
        s[m1], sd[m1], sdd[m1] = 0.5 * A * t[m1] ** 2, A * t[m1], A
        d_acc = 0.5 * A * ta ** 2
        s[m2], sd[m2], sdd[m2] = d_acc + V * (t[m2] - ta), V, 0.0
        tr = T - t[m3]
        s[m3], sd[m3], sdd[m3] = self.length - 0.5 * A * tr ** 2, A * tr, -A
        at_end = t >= T
        sdd[at_end] = 0.0
        return s, sd, sdd


@dataclass
class SCurve(Profile):
    """Jerk-limited rest-to-rest law (7 segments; some may vanish).  Time-optimal for the limits."""

    length: float
    v_max: float
    a_max: float
    j_max: float

    def __post_init__(self):
        if not (self.length >= 0 and self.v_max > 0 and self.a_max > 0 and self.j_max > 0):
            raise ValueError(f"SCurve needs positive limits; got {self}")
        L, v, a, j = self.length, self.v_max, self.a_max, self.j_max
        # reach v with (possibly reduced) acceleration; shrink v until the accel+decel fit in L
        def dist(vp):
            ap = min(a, math.sqrt(vp * j))
            tj = ap / j
            ta = vp / ap - tj if ap > 0 else 0.0   # constant-acceleration time
            return vp * (2 * tj + ta), ap, tj, ta  # accel phase covers vp/2 * (2 tj + ta); x2 for decel
        vp = v
        d, ap, tj, ta = dist(vp)
        if d > L:
            lo, hi = 0.0, v
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                if dist(mid)[0] > L:
                    hi = mid
                else:
                    lo = mid
            vp = lo
            d, ap, tj, ta = dist(vp)
        self.v_peak, self.a_peak, self.tj, self.ta = vp, ap, tj, ta
        self.tv = (L - d) / vp if vp > 0 else 0.0
        T1 = 2 * tj + ta
        self.duration = 2 * T1 + self.tv
        # knots of the jerk sequence: +j, 0, -j, 0(cruise), -j, 0, +j
        durs = [tj, ta, tj, self.tv, tj, ta, tj]
        jerks = [j, 0.0, -j, 0.0, -j, 0.0, j]
        knots = [(0.0, 0.0, 0.0, 0.0)]          # (t, s, v, a) at each knot
        for dt, jj in zip(durs, jerks):
            t0, s0, v0, a0 = knots[-1]
            knots.append((t0 + dt, s0 + v0 * dt + a0 * dt ** 2 / 2 + jj * dt ** 3 / 6,
                          v0 + a0 * dt + jj * dt ** 2 / 2, a0 + jj * dt))
        self._knots = np.array(knots)
        self._jerks = np.array(jerks)
        self.switch_times = tuple(self._knots[1:, 0])

    def sample(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        k = np.clip(np.searchsorted(self._knots[:, 0], t, side="right") - 1, 0, 6)
        t0, s0, v0, a0 = (self._knots[k, c] for c in range(4))
        jj = self._jerks[k]
        dt = t - t0
        s = s0 + v0 * dt + a0 * dt ** 2 / 2 + jj * dt ** 3 / 6
        sd = v0 + a0 * dt + jj * dt ** 2 / 2
        sdd = a0 + jj * dt
        s = np.minimum(s, self.length)
        return s, sd, sdd


# ------------------------------------------------------------------ trajectories
class Trajectory:
    duration: float

    def sample(self, t):
        raise NotImplementedError

    def sample_uniform(self, rate_hz: float):
        """Sample at a fixed rate from 0 to duration inclusive: (t, p, v, a)."""
        n = int(math.floor(self.duration * rate_hz + 1e-9)) + 1
        t = np.arange(n) / rate_hz
        if t[-1] < self.duration - 1e-12:
            t = np.r_[t, self.duration]
        return (t, *self.sample(t))


@dataclass
class LineTrajectory(Trajectory):
    """Straight line from start to end (m) under a 1-D motion law of the same length."""

    start: np.ndarray
    end: np.ndarray
    profile: Profile

    def __post_init__(self):
        self.start = np.asarray(self.start, dtype=float)
        self.end = np.asarray(self.end, dtype=float)
        L = float(np.linalg.norm(self.end - self.start))
        if abs(L - self.profile.length) > 1e-9:
            raise ValueError(f"profile length {self.profile.length} != line length {L}")
        self.direction = (self.end - self.start) / L if L > 0 else np.zeros(3)
        self.duration = self.profile.duration

    def sample(self, t):
        s, sd, sdd = self.profile.sample(t)
        d = self.direction
        return self.start + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d


def paper_line(axis: str = "x", center=(0.0, 0.0, 0.32), length: float = 0.525,
               v_max: float = 7.0, a_max: float = 100.0) -> LineTrajectory:
    """The paper's test motion (Fig. 4): a line along x or y through `center`, trapezoidal law."""
    d = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0])}[axis]
    c = np.asarray(center, dtype=float)
    return LineTrajectory(c - d * length / 2, c + d * length / 2, Trapezoid(length, v_max, a_max))


@dataclass
class Concatenation(Trajectory):
    """Segments played one after the other (each must start where the previous one ends, at rest)."""

    segments: list
    dwell: float = 0.0

    def __post_init__(self):
        self.starts = np.cumsum([0.0] + [s.duration + self.dwell for s in self.segments[:-1]])
        self.duration = float(self.starts[-1] + self.segments[-1].duration)

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p = np.empty((len(t), 3)); v = np.zeros((len(t), 3)); a = np.zeros((len(t), 3))
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            m = k == i
            if m.any():
                p[m], v[m], a[m] = seg.sample(t[m] - self.starts[i])
        return p, v, a

    def segment_bounds(self):
        """(start, end) times of each segment."""
        return [(float(s0), float(s0 + seg.duration)) for s0, seg in zip(self.starts, self.segments)]


# ------------------------------------------------------------------ interpolation of sampled trajectories
def catmull_rom_rates(t_pts, p) -> np.ndarray:
    """The rates hermite_sample gives points without velocities: central differences, rest at
    both ends."""
    v = np.zeros_like(p, dtype=float)
    v[1:-1] = (p[2:] - p[:-2]) / (t_pts[2:] - t_pts[:-2])[:, None]
    return v


def hermite_sample(t_pts, p, v=None, a=None, t=None):
    """Interpolate a point trajectory (times t_pts (M,), p (M, D), optional v, a) at times t.

    With accelerations: quintic Hermite per segment (C2, exact for quintic data); with
    velocities only: cubic Hermite (C1); positions only: cubic Hermite with Catmull-Rom rates
    and rest at both ends.  Returns (p, v, a) at t, each (N, D); t is clamped to the ends.

    p, v and a stay mutually consistent (a = d2p/dt2).  Next to an acceleration STEP in the
    samples (the trapezoid's switches) the quintic overshoots, up to ~37 % between 1 kHz points;
    validation checks the interpolated reference, so limits stay honest.  Cubic positions with
    linearly interpolated accelerations were measured as the alternative: the same closed-loop
    error on the paper's lines (0.197 / 0.192 mm RMS both ways), so the consistent C2 form stays.
    """
    t_pts = np.asarray(t_pts, dtype=float)
    p = np.asarray(p, dtype=float)
    M, D = p.shape
    if M == 1:
        n = len(np.atleast_1d(t))
        return np.repeat(p, n, 0), np.zeros((n, D)), np.zeros((n, D))
    v = catmull_rom_rates(t_pts, p) if v is None else np.asarray(v, dtype=float)
    quintic = a is not None
    a = np.asarray(a, dtype=float) if quintic else np.zeros_like(p)
    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), t_pts[0], t_pts[-1])
    k = np.clip(np.searchsorted(t_pts, t, side="right") - 1, 0, M - 2)
    h = (t_pts[k + 1] - t_pts[k])[:, None]
    s = ((t - t_pts[k]) / h[:, 0])[:, None]
    p0, p1, v0, v1, a0, a1 = p[k], p[k + 1], v[k] * h, v[k + 1] * h, a[k] * h * h, a[k + 1] * h * h
    if quintic:
        # quintic Hermite basis on s in [0, 1] (derivatives w.r.t. s, scaled by h)
        s2, s3, s4, s5 = s * s, s ** 3, s ** 4, s ** 5
        H = [1 - 10 * s3 + 15 * s4 - 6 * s5, s - 6 * s3 + 8 * s4 - 3 * s5, 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
             10 * s3 - 15 * s4 + 6 * s5, -4 * s3 + 7 * s4 - 3 * s5, 0.5 * s3 - s4 + 0.5 * s5]
        dH = [-30 * s2 + 60 * s3 - 30 * s4, 1 - 18 * s2 + 32 * s3 - 15 * s4, s - 4.5 * s2 + 6 * s3 - 2.5 * s4,
              30 * s2 - 60 * s3 + 30 * s4, -12 * s2 + 28 * s3 - 15 * s4, 1.5 * s2 - 4 * s3 + 2.5 * s4]
        ddH = [-60 * s + 180 * s2 - 120 * s3, -36 * s + 96 * s2 - 60 * s3, 1 - 9 * s + 18 * s2 - 10 * s3,
               60 * s - 180 * s2 + 120 * s3, -24 * s + 84 * s2 - 60 * s3, 3 * s - 12 * s2 + 10 * s3]
        c = (p0, v0, a0, p1, v1, a1)
        pos = sum(Hi * ci for Hi, ci in zip(H, c))
        vel = sum(Hi * ci for Hi, ci in zip(dH, c)) / h
        acc = sum(Hi * ci for Hi, ci in zip(ddH, c)) / (h * h)
    else:
        s2, s3 = s * s, s ** 3
        c = (p0, v0, p1, v1)
        H = [2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2]
        dH = [6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s]
        ddH = [12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2]
        pos = sum(Hi * ci for Hi, ci in zip(H, c))
        vel = sum(Hi * ci for Hi, ci in zip(dH, c)) / h
        acc = sum(Hi * ci for Hi, ci in zip(ddH, c)) / (h * h)
    return pos, vel, acc


@dataclass
class SampledTrajectory(Trajectory):
    """A trajectory given as points (time_from_start, p[, v[, a]]), interpolated by Hermite splines."""

    t_pts: np.ndarray
    p: np.ndarray
    v: np.ndarray | None = None
    a: np.ndarray | None = None

    def __post_init__(self):
        self.duration = float(self.t_pts[-1])

    def sample(self, t):
        return hermite_sample(self.t_pts, self.p, self.v, self.a, t)


def ruckig_move(start_p, start_v, start_a, goal, v_max, a_max, j_max, rate_hz=1000.0) -> SampledTrajectory:
    """Jerk-limited point-to-point move in Cartesian space from any state (ruckig) whose speed,
    acceleration and jerk norms stay within v_max, a_max, j_max (a start state within them),
    resampled to points at `rate_hz` (with velocities and accelerations)."""
    from ruckig import InputParameter, Result, Ruckig, Synchronization
    from ruckig import Trajectory as RTraj
    inp = InputParameter(3)
    inp.current_position = [float(x) for x in start_p]
    inp.current_velocity = [float(x) for x in start_v]
    inp.current_acceleration = [float(x) for x in start_a]
    inp.target_position = [float(x) for x in goal]
    inp.target_velocity = [0.0, 0.0, 0.0]
    inp.target_acceleration = [0.0, 0.0, 0.0]
    # the limits are Cartesian norms: from rest the move is a straight line (phase-synchronised),
    # so each axis gets its share along the line; from a moving state each axis gets 1/sqrt(3)
    v0, a0 = np.asarray(start_v, float), np.asarray(start_a, float)
    d = np.asarray(goal, float) - np.asarray(start_p, float)
    if np.abs(v0).max() < 1e-9 and np.abs(a0).max() < 1e-9 and np.linalg.norm(d) > 1e-12:
        w = np.maximum(np.abs(d) / np.linalg.norm(d), 1e-3)
    else:
        w = np.full(3, 1.0 / math.sqrt(3.0))
    inp.max_velocity = (v_max * w).tolist()
    inp.max_acceleration = (a_max * w).tolist()
    inp.max_jerk = (j_max * w).tolist()
    inp.synchronization = Synchronization.Phase     # straight line when starting at rest
    traj = RTraj(3)
    res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not plan the move: {res}")
    return _resampled(traj, rate_hz)


def _resampled(traj, rate_hz: float) -> SampledTrajectory:
    """A ruckig trajectory as points at `rate_hz` (with velocities and accelerations), ending at rest."""
    T = max(traj.duration, 1.0 / rate_hz)
    n = int(math.ceil(T * rate_hz))
    ts = np.linspace(0.0, T, n + 1)
    P, V, A = (np.array(x) for x in zip(*[traj.at_time(float(t)) for t in ts]))
    V[-1] = A[-1] = 0.0
    return SampledTrajectory(ts, P, V, A)


def ruckig_blend(start, start_v, start_a, target, target_v, target_a, v_max, a_max, j_max, min_duration: float,
                 rate_hz=1000.0) -> SampledTrajectory:
    """Jerk-limited move in any 3-dof space from a moving state to a target state (position,
    velocity, acceleration), per-dof limits, taking at least min_duration (ruckig, the dofs
    synchronised in time): how a preemption continues a moving reference to a goal's first point
    without a jump in position, velocity or acceleration.  Resampled like :func:`ruckig_move`
    (the end keeps the target's velocity and acceleration)."""
    from ruckig import InputParameter, Result, Ruckig, Synchronization
    from ruckig import Trajectory as RTraj
    inp = InputParameter(3)
    inp.current_position, inp.current_velocity, inp.current_acceleration = (
        [float(x) for x in a] for a in (start, start_v, start_a))
    inp.target_position, inp.target_velocity, inp.target_acceleration = (
        [float(x) for x in a] for a in (target, target_v, target_a))
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (
        [float(x) for x in np.broadcast_to(a, 3)] for a in (v_max, a_max, j_max))
    inp.synchronization = Synchronization.Time
    inp.minimum_duration = float(min_duration)
    traj = RTraj(3)
    res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not plan the blend: {res}")
    T = max(traj.duration, 1.0 / rate_hz)
    ts = np.linspace(0.0, T, int(math.ceil(T * rate_hz)) + 1)
    P, V, A = (np.array(x) for x in zip(*[traj.at_time(float(t)) for t in ts]))
    return SampledTrajectory(ts, P, V, A)


def ruckig_stop(start_p, start_v, start_a, a_max, j_max, rate_hz=1000.0) -> SampledTrajectory:
    """Jerk-limited, time-optimal stop from a moving state (ruckig's velocity interface: target
    velocity and acceleration 0, the position where it ends), in any 3-dof space (Cartesian m or
    joint rad); a_max, j_max scalars or per dof.  Resampled like :func:`ruckig_move`."""
    from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization
    from ruckig import Trajectory as RTraj
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [float(x) for x in start_p]
    inp.current_velocity = [float(x) for x in start_v]
    inp.current_acceleration = [float(x) for x in start_a]
    inp.target_velocity = [0.0, 0.0, 0.0]
    inp.target_acceleration = [0.0, 0.0, 0.0]
    inp.max_velocity = [1e9] * 3                     # not used by the velocity interface
    inp.max_acceleration = [float(x) for x in np.broadcast_to(a_max, 3)]
    inp.max_jerk = [float(x) for x in np.broadcast_to(j_max, 3)]
    inp.synchronization = Synchronization.Phase     # the stop keeps the direction of motion
    traj = RTraj(3)
    res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        inp.synchronization = Synchronization.Time
        res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not plan the stop: {res}")
    return _resampled(traj, rate_hz)

# ------------------------------------------------------------------ pick-and-place, circle, waypoints
@dataclass
class AxisMoves(Trajectory):
    """Independent 1-D moves per axis that may overlap in time: a list of
    (axis 0/1/2, start time s, distance m (signed), Profile).  Overlapping the vertical and
    horizontal moves rounds the corners of a pick-and-place gate smoothly."""

    start: np.ndarray
    moves: list

    def __post_init__(self):
        self.start = np.asarray(self.start, dtype=float)
        self.duration = max(t0 + prof.duration for _, t0, _, prof in self.moves)

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p = np.repeat(self.start[None], len(t), 0)
        v = np.zeros_like(p); a = np.zeros_like(p)
        for axis, t0, dist, prof in self.moves:
            s, sd, sdd = prof.sample(t - t0)
            sign = 1.0 if dist >= 0 else -1.0
            p[:, axis] += sign * s
            v[:, axis] += sign * sd
            a[:, axis] += sign * sdd
        return p, v, a


def pick_and_place(center=(0.0, 0.0, 0.40), up: float = 0.025, across: float = 0.305, cycles: int = 1,
                   v_max: float = 4.0, a_max: float = 100.0, j_max: float = 5000.0, overlap: float = 0.6,
                   dwell: float = 0.05, axis: int = 0) -> Concatenation:
    """The industry's 25/305/25 mm cycle: up `up`, across `across` (along `axis`), down, dwell,
    and back, `cycles` times.  Base frame z points down, so 'up' is -z.  Each horizontal move
    starts when the lift has done `overlap` of its time and the descent starts that much before
    the horizontal move ends: smooth (jerk-limited) corners, rest at pick and place."""
    if cycles < 1:
        raise ValueError("cycles must be >= 1")
    c = np.asarray(center, dtype=float)
    e = np.eye(3)[axis]
    pick, place = c - e * across / 2, c + e * across / 2
    zprof = SCurve(up, v_max, a_max, j_max)
    xprof = SCurve(across, v_max, a_max, j_max)
    t_x = overlap * zprof.duration
    t_down = t_x + xprof.duration - overlap * zprof.duration

    def leg(start, sign):
        return AxisMoves(start, [(2, 0.0, -up, zprof), (axis, t_x, sign * across, xprof), (2, t_down, up, zprof)])
    segs = []
    for _ in range(cycles):
        segs += [leg(pick, +1.0), leg(place, -1.0)]
    return Concatenation(segs, dwell=dwell)


@dataclass
class CircleTrajectory(Trajectory):
    """A horizontal circle (radius m, about `center`), angle under an S-curve law: rest to rest,
    `revolutions` turns, peak speed <= v_max.  Starts and ends at center + radius * e_x."""

    center: np.ndarray
    radius: float
    v_max: float = 1.0
    a_max: float = 20.0
    j_max: float = 1000.0
    revolutions: float = 1.0

    def __post_init__(self):
        self.center = np.asarray(self.center, dtype=float)
        if self.radius <= 0:
            raise ValueError("radius must be > 0")
        # tangential limits; the centripetal v^2/r is checked by validation against the robot limits
        self.profile = SCurve(2 * math.pi * self.radius * self.revolutions, self.v_max, self.a_max, self.j_max)
        self.duration = self.profile.duration

    def sample(self, t):
        s, sd, sdd = self.profile.sample(t)
        r = self.radius
        th, w, al = s / r, sd / r, sdd / r
        c, sn = np.cos(th), np.sin(th)
        p = self.center + np.stack([r * c, r * sn, np.zeros_like(c)], axis=1)
        v = np.stack([-r * sn * w, r * c * w, np.zeros_like(c)], axis=1)
        a = np.stack([-r * (c * w * w + sn * al), r * (-sn * w * w + c * al), np.zeros_like(c)], axis=1)
        return p, v, a


def waypoints(points, v_max: float = 1.0, a_max: float = 20.0, j_max: float = 1000.0, dwell: float = 0.0) -> Concatenation:
    """Straight S-curve lines through a list of points (m), at rest at each point."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"waypoints: need >= 2 points of (x, y, z), got shape {pts.shape}")
    segs = []
    for a, b in zip(pts[:-1], pts[1:]):
        L = float(np.linalg.norm(b - a))
        if L == 0:
            continue
        segs.append(LineTrajectory(a, b, SCurve(L, v_max, a_max, j_max)))
    return Concatenation(segs, dwell=dwell)


def load_waypoints(path) -> np.ndarray:
    """Points from a CSV (x,y,z per line, '#' comments, optional header) or YAML (list, or {points: [...]})."""
    import yaml
    from pathlib import Path
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        doc = yaml.safe_load(text)
        pts = doc["points"] if isinstance(doc, dict) else doc
    else:
        pts = []
        for line in text.splitlines():
            line = line.split("#")[0].strip()
            if not line:
                continue
            try:
                pts.append([float(x) for x in line.replace(";", ",").split(",")])
            except ValueError:
                if pts:
                    raise ValueError(f"{path}: bad line {line!r}") from None
    arr = np.asarray(pts, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{path}: expected rows of x, y, z (m), got shape {arr.shape}")
    return arr
