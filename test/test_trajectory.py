"""Trajectory generators: limits respected exactly, continuity, the 25/305/25 geometry."""
import numpy as np
import pytest

from delta_control.control.trajectory import (CircleTrajectory, SCurve, Trapezoid, hermite_sample, load_waypoints,
                                      paper_line, pick_and_place, ruckig_move, waypoints)


def fd(traj, n=20001):
    t = np.linspace(0, traj.duration, n)
    p, v, a = traj.sample(t)
    return t, p, v, a


def test_paper_line_reaches_7ms_at_100ms2():
    tr = paper_line("x")
    t, p, v, a = fd(tr)
    assert np.isclose(np.abs(v).max(), 7.0) and np.isclose(np.abs(a).max(), 100.0)
    assert np.allclose(p[0], [-0.2625, 0, 0.32]) and np.allclose(p[-1], [0.2625, 0, 0.32])
    assert np.isclose(tr.duration, 2 * 0.07 + 0.035 / 7.0)
    # velocity is the derivative of position (continuity)
    assert np.allclose(np.gradient(p[:, 0], t), v[:, 0], atol=7.0 * 2e-3)


@pytest.mark.parametrize("L,v,a,j", [(0.305, 4.0, 100.0, 5000.0), (0.025, 4.0, 100.0, 5000.0), (1.0, 2.0, 30.0, 100.0)])
def test_scurve_respects_its_limits_and_is_continuous(L, v, a, j):
    s = SCurve(L, v, a, j)
    t = np.linspace(0, s.duration, 200001)
    x, xd, xdd = s.sample(t)
    assert np.isclose(x[-1], L, atol=1e-9) and abs(xd[-1]) < 1e-9 and abs(xdd[-1]) < 1e-6
    assert xd.max() <= v * (1 + 1e-9) and np.abs(xdd).max() <= a * (1 + 1e-9)
    jerk = np.diff(xdd) / np.diff(t)
    assert np.abs(jerk).max() <= j * (1 + 1e-6)
    assert np.allclose(np.gradient(x, t), xd, atol=v * 1e-3)
    assert (np.diff(x) >= -1e-15).all()                          # never backs up


def test_scurve_is_time_optimal_against_ruckig():
    """ruckig (an independent, time-optimal jerk-limited planner) finds the same duration."""
    for L, v, a, j in [(0.305, 4.0, 100.0, 5000.0), (0.02, 1.0, 30.0, 1000.0)]:
        mine = SCurve(L, v, a, j).duration
        r = ruckig_move([0, 0, 0], [0, 0, 0], [0, 0, 0], [L, 0, 0], v, a, j)
        assert abs(mine - r.duration) < 2e-3       # ruckig's duration is resampled to 1 ms


def test_pick_and_place_geometry():
    pp = pick_and_place(center=(0.0, 0.0, 0.40), cycles=2)
    t, p, v, a = fd(pp, 100001)
    assert np.isclose(p[:, 0].max() - p[:, 0].min(), 0.305)
    assert np.isclose(p[:, 2].max() - p[:, 2].min(), 0.025)       # 25 mm up (z down: smaller z)
    assert np.isclose(p[:, 2].max(), 0.40) and np.isclose(p[:, 2].min(), 0.375)
    assert np.allclose(p[0], p[-1])                                 # back at the pick point
    assert np.abs(np.diff(p, axis=0)).max() < 1e-3                  # continuous
    assert np.abs(v).max() <= 4.0 + 1e-9 and np.abs(a).max() <= 100.0 + 1e-6
    # the corners are rounded: while moving across fast, the platform is never at pick height
    fast = np.abs(v[:, 0]) > 1.0
    assert (p[fast, 2] < 0.40 - 0.005).all()


def test_circle_closes_and_is_smooth():
    c = CircleTrajectory(np.array([0.0, 0.0, 0.35]), 0.1, v_max=1.0, revolutions=1)
    t, p, v, a = fd(c)
    assert np.allclose(p[0], p[-1], atol=1e-9)
    assert np.allclose(np.linalg.norm(p[:, :2], axis=1), 0.1)
    assert np.allclose(np.gradient(p[:, 1], t), v[:, 1], atol=2e-3)


def test_waypoints_from_csv_and_yaml(tmp_path):
    f = tmp_path / "w.csv"
    f.write_text("# x, y, z\nx,y,z\n0,0,0.32\n0.1,0,0.32\n0.1,0.1,0.35\n")
    pts = load_waypoints(f)
    assert pts.shape == (3, 3)
    g = tmp_path / "w.yaml"
    g.write_text("points:\n  - [0, 0, 0.32]\n  - [0.1, 0, 0.32]\n")
    assert load_waypoints(g).shape == (2, 3)
    tr = waypoints(pts)
    _, p, _, _ = fd(tr)
    assert np.allclose(p[-1], pts[-1])
    with pytest.raises(ValueError):
        waypoints(pts[:1])


def test_hermite_interpolation_reproduces_a_quintic_exactly():
    T = np.linspace(0, 1, 6)
    f = lambda t: np.stack([t ** 5, 3 * t ** 3, np.ones_like(t)], 1)
    df = lambda t: np.stack([5 * t ** 4, 9 * t ** 2, 0 * t], 1)
    ddf = lambda t: np.stack([20 * t ** 3, 18 * t, 0 * t], 1)
    tq = np.linspace(0, 1, 97)
    p, v, a = hermite_sample(T, f(T), df(T), ddf(T), tq)
    assert np.allclose(p, f(tq), atol=1e-12) and np.allclose(v, df(tq), atol=1e-10) and np.allclose(a, ddf(tq), atol=1e-8)


def test_interpolated_reference_is_self_consistent():
    """a = dv/dt and v = dp/dt of the interpolant itself (what the feedforward relies on)."""
    t, P, V, A = paper_line("x").sample_uniform(1000)
    tq = np.linspace(0, t[-1], 20001)
    p, v, a = hermite_sample(t, P, V, A, tq)
    assert np.allclose(np.gradient(p[:, 0], tq), v[:, 0], atol=1e-3)
    assert np.allclose(np.gradient(v[:, 0], tq)[1:-1], a[1:-1, 0], atol=2.0)


def test_a_stop_on_the_path_stays_on_it_and_decelerates_within_its_limit():
    """path_stop against finite differences of its own positions (the oracle for q_dot, q_ddot):
    from the 7 m/s cruise of a line the stop stays on the line, its speed only falls, its
    deceleration stays within the limit given, and it ends at rest."""
    from delta_control.control.path_stop import stop_on_path
    rate, dec = 5000.0, 50.0
    t, p, v, a = paper_line("x", center=(0.0, 0.0, 0.32), length=3.0).sample_uniform(rate)   # long cruise
    q = p.copy()                                    # a 'joint' path equal to the platform's: both checked
    k = int(np.argmax(np.linalg.norm(v, axis=1) > 6.9)) + 20        # cruising at 7 m/s
    Q, QD, QDD, Pp, PD, PDD = stop_on_path(q, v, a, p, v, a, k, rate, np.full(3, 1e9), dec)
    dt = 1.0 / rate
    assert np.allclose(Pp[0], p[k]) and np.allclose(PD[0], v[k])
    assert np.abs(Pp[:, 1]).max() < 1e-12 and np.allclose(Pp[:, 2], 0.32)          # on the line
    sp = PD[:, 0]
    assert (np.diff(sp) <= 1e-9).all() and abs(sp[-1]) < 1e-9                        # only slower, to rest
    fd_v = np.gradient(Pp[:, 0], dt)
    fd_a = np.gradient(PD[:, 0], dt)
    assert np.abs(fd_v[1:-1] - PD[1:-1, 0]).max() < 0.01 * 7.0                        # q_dot = dq/dt
    assert np.abs(fd_a[2:-2] - PDD[2:-2, 0]).max() < 0.02 * dec                       # q_ddot = dq_dot/dt
    assert PDD[:, 0].min() > -1.02 * dec and abs(PDD[0, 0]) < 0.05 * dec              # within the limit, no step
    assert np.allclose(Q, Pp) and np.allclose(QD, PD)
    dist = Pp[-1, 0] - p[k, 0]
    assert 0.9 * 1.5 * 7.0 ** 2 / dec / 2 < dist < 1.1 * 1.5 * 7.0 ** 2 / dec / 2   # v0 T / 2, T = 1.5 v0 / a
    # from near the end the stop ends at the path's end, which it reaches at rest
    Q, QD, *_ = stop_on_path(q, v, a, p, v, a, len(t) - 30, rate, np.full(3, 1e9), dec)
    assert np.allclose(Q[-1], p[-1]) and np.abs(QD[-1]).max() < 1e-9
