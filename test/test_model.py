"""The Delta model against independent oracles: the loop constraint (Eq 16), finite differences,
a virtual-work derivation written here from scratch, and energy balance."""
import numpy as np
import pytest

from delta_control.model.robot import DeltaRobot, WorkspaceError

ROBOT = DeltaRobot()
P = ROBOT.params


def usable_grid(n=9):
    xs = np.linspace(-0.28, 0.28, n)
    zs = np.linspace(0.22, 0.52, n)
    g = np.array(np.meshgrid(xs, xs, zs)).reshape(3, -1).T
    ok = ROBOT.in_workspace(g)
    assert ok.sum() > 0.3 * len(g), "grid should lie mostly in the usable volume"
    return g[ok]


def gamma(p, theta):
    """Eq 16, written out as printed (global frame)."""
    out = []
    for i, phi in enumerate(P.phi):
        c, s = np.cos(phi), np.sin(phi)
        t = theta[:, i]
        out.append((p[:, 0] + P.b * c - P.a * c - P.l1 * c * np.cos(t)) ** 2
                   + (p[:, 1] + P.b * s - P.a * s - P.l1 * s * np.cos(t)) ** 2
                   + (p[:, 2] - P.l1 * np.sin(t)) ** 2 - P.l2 ** 2)
    return np.stack(out, axis=1)


def smooth_path(t):
    """A smooth 3-D path inside the workspace with analytic p, p_dot, p_ddot."""
    c = np.array([0.02, -0.03, 0.34])
    A = np.array([0.12, 0.09, 0.06])
    w = np.array([7.0, 11.0, 5.0])
    ph = np.array([0.3, 1.1, -0.4])
    arg = w * t[:, None] + ph
    return c + A * np.sin(arg), A * w * np.cos(arg), -A * w * w * np.sin(arg)


def test_ik_satisfies_loop_constraint_eq16():
    p = usable_grid()
    theta = ROBOT.inverse_kinematics(p)
    assert np.abs(gamma(p, theta)).max() < 1e-12


def test_fk_inverts_ik_over_the_workspace():
    p = usable_grid()
    theta = ROBOT.inverse_kinematics(p)
    assert np.abs(ROBOT.forward_kinematics(theta) - p).max() < 1e-12
    # single-sample path too
    for q in p[::37]:
        assert np.abs(ROBOT.forward_kinematics(ROBOT.inverse_kinematics(q)) - q).max() < 1e-12


def test_working_mode_has_elbows_out():
    """theta2 = +acos(kappa): the knee bends outward (0 < theta2 < pi); at the centre the arms
    point outward and slightly down, as on the prototype."""
    t2, _ = ROBOT.passive_angles(usable_grid())
    assert ((t2 > 0) & (t2 < np.pi)).all()
    th = ROBOT.inverse_kinematics(np.array([0.0, 0.0, 0.32]))
    assert np.allclose(th, th[0]) and 0.0 < th[0] < 0.3


def test_jacobian_matches_finite_differences_of_ik():
    t = np.linspace(0.0, 1.0, 60)
    p, v, _ = smooth_path(t)
    h = 1e-6
    fd = (ROBOT.inverse_kinematics(p + h * v) - ROBOT.inverse_kinematics(p - h * v)) / (2 * h)
    J = ROBOT.jacobian(p)
    assert np.allclose(np.einsum("nij,nj->ni", J, v), fd, rtol=1e-6, atol=1e-7)
    assert np.allclose(ROBOT.joint_velocities(p, v), fd, rtol=1e-6, atol=1e-7)


def test_rates_and_accelerations_match_time_derivatives_of_ik():
    t = np.linspace(0.0, 1.0, 80)
    h = 1e-4
    p, v, a = smooth_path(t)
    th = lambda tt: ROBOT.inverse_kinematics(smooth_path(tt)[0])
    fd_v = (th(t + h) - th(t - h)) / (2 * h)
    fd_a = (th(t + h) - 2 * th(t) + th(t - h)) / h ** 2
    td = ROBOT.joint_velocities(p, v)
    tdd = ROBOT.joint_accelerations(p, v, a)
    assert np.allclose(td, fd_v, rtol=1e-6, atol=1e-6)
    assert np.abs(tdd - fd_a).max() < 1e-5 * np.abs(fd_a).max()


def test_passive_rates_eq9_match_finite_differences():
    """Eq 9 needs the leg-frame velocity R^T p_dot; this fails with the printed global components."""
    t = np.linspace(0.0, 1.0, 50)
    h = 1e-5
    p, v, _ = smooth_path(t)
    _, t2d, t3d = ROBOT.joint_velocities(p, v, passive=True)
    (t2p, t3p), (t2m, t3m) = ROBOT.passive_angles(smooth_path(t + h)[0]), ROBOT.passive_angles(smooth_path(t - h)[0])
    assert np.allclose(t2d, (t2p - t2m) / (2 * h), rtol=1e-5, atol=1e-6)
    assert np.allclose(t3d, (t3p - t3m) / (2 * h), rtol=1e-5, atol=1e-6)


def virtual_work_torque(p, v, a, f_ext, h=2e-5):
    """Independent derivation: power balance tau . theta_dot = d/dt(kinetic) + d/dt(potential) - f.p_dot
    gives tau = Ia th_dd - G cos th + J^-T (Mp (p_dd - g e_z) - f_ext), with J and th_dd taken
    here from finite differences of the IK and the inertias from the raw Table II values."""
    Ia = P.gear_ratio ** 2 * P.motor_inertia + P.I1 + P.m2 * P.l1 ** 2   # elbow point mass m2 at l1
    G = (P.m1 * P.l1c + P.m2 * P.l1) * P.gravity
    Mp = P.m_platform + P.payload + 3 * P.m2
    th = ROBOT.inverse_kinematics(p)
    J = np.stack([(ROBOT.inverse_kinematics(p + 1e-6 * e) - ROBOT.inverse_kinematics(p - 1e-6 * e)) / 2e-6
                  for e in np.eye(3)], axis=2)                           # d theta / d p
    tdd = (ROBOT.inverse_kinematics(p + h * v + 0.5 * h * h * a) - 2 * th
           + ROBOT.inverse_kinematics(p - h * v + 0.5 * h * h * a)) / h ** 2
    w = Mp * (a - np.array([0.0, 0.0, P.gravity])) - f_ext
    return Ia * tdd - G * np.cos(th) + np.linalg.solve(np.swapaxes(J, 1, 2), w[:, :, None])[:, :, 0]


def test_inverse_dynamics_matches_virtual_work_derivation():
    rng = np.random.default_rng(3)
    p = usable_grid(7)
    p = p[(np.abs(p[:, :2]).max(axis=1) < 0.2) & (p[:, 2] < 0.45)]   # away from the margins, for the FD oracle
    v = rng.normal(0, 2.0, p.shape)
    a = rng.normal(0, 60.0, p.shape)
    f = rng.normal(0, 10.0, p.shape)
    tau = ROBOT.inverse_dynamics(p, v, a, f_ext=f)
    ref = virtual_work_torque(p, v, a, f)
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert (np.abs(tau - ref) / scale).max() < 1e-5


def test_external_force_sign_matches_statics():
    """A downward (+z) load on the platform at rest must be held by torques that lift: the
    static torques equal J^-T (-f) on top of gravity, i.e. Eq 10 with F = -f_ext."""
    p = np.array([0.05, -0.02, 0.33])
    zero = np.zeros(3)
    f = np.array([0.0, 0.0, 20.0])
    d_tau = ROBOT.inverse_dynamics(p, zero, zero, f_ext=f) - ROBOT.inverse_dynamics(p, zero, zero)
    J = ROBOT.jacobian(p)
    assert np.allclose(J.T @ d_tau, -f, atol=1e-9)
    # pushing the platform down needs arms that pull it up: theta > 0 is arm down, so tau < 0
    assert (d_tau < 0).all()


def test_energy_balance_along_a_trajectory():
    """tau . theta_dot = dE/dt for the simplified model's total energy, computed from raw Table II values."""
    t = np.linspace(0.0, 1.0, 101)
    h = 1e-5

    def energy(tt):
        p, v, _ = smooth_path(tt)
        th = ROBOT.inverse_kinematics(p)
        td = ROBOT.joint_velocities(p, v)
        Mp = P.m_platform + P.payload + 3 * P.m2
        Ia = P.gear_ratio ** 2 * P.motor_inertia + P.I1 + P.m2 * P.l1 ** 2
        kin = 0.5 * Mp * (v ** 2).sum(1) + 0.5 * Ia * (td ** 2).sum(1)
        pot = -Mp * P.gravity * p[:, 2] - ((P.m1 * P.l1c + P.m2 * P.l1) * P.gravity * np.sin(th)).sum(1)
        return kin + pot

    p, v, a = smooth_path(t)
    tau = ROBOT.inverse_dynamics(p, v, a)
    power = (tau * ROBOT.joint_velocities(p, v)).sum(1)
    dEdt = (energy(t + h) - energy(t - h)) / (2 * h)
    assert np.abs(power - dEdt).max() < 1e-6 * np.abs(power).max()


def test_joint_space_form_reproduces_inverse_dynamics():
    t = np.linspace(0.0, 1.0, 40)
    p, v, a = smooth_path(t)
    r = ROBOT.inverse_dynamics(p, v, a, full=True)
    M, h = ROBOT.joint_space(r.theta, r.theta_dot)
    assert np.allclose(np.einsum("nij,nj->ni", M, r.theta_ddot) + h, r.tau, atol=1e-9)
    assert np.allclose(M, np.swapaxes(M, 1, 2))
    assert (np.linalg.eigvalsh(M) > 0).all()
    # forward dynamics inverts it
    assert np.allclose(ROBOT.forward_dynamics(r.theta, r.theta_dot, r.tau), r.theta_ddot, atol=1e-7)


def test_single_sample_path_equals_batch():
    rng = np.random.default_rng(5)
    p = usable_grid(5)
    v = rng.normal(0, 3.0, p.shape)
    a = rng.normal(0, 80.0, p.shape)
    batch = ROBOT.inverse_dynamics(p, v, a, full=True)
    for i in range(len(p)):
        th, td, tdd, tau = ROBOT.fast.inverse_dynamics(p[i], v[i], a[i])
        assert np.allclose(th, batch.theta[i], atol=1e-12)
        assert np.allclose(td, batch.theta_dot[i], rtol=1e-10, atol=1e-10)
        assert np.allclose(tdd, batch.theta_ddot[i], rtol=1e-10, atol=1e-9)
        assert np.allclose(tau, batch.tau[i], rtol=1e-10, atol=1e-10)
        M, h = ROBOT.joint_space(th, td)
        Mb, hb = ROBOT.joint_space(batch.theta[i:i + 1], batch.theta_dot[i:i + 1])
        assert np.allclose(M, Mb[0], atol=1e-12) and np.allclose(h, hb[0], atol=1e-10)


def test_the_compiled_model_equals_its_python_path_to_1e_12_and_fails_alike():
    """model/compiled.py runs fastpath's kernels compiled by numba; the Python path (the same
    source in CPython) is the reference: every output within 1e-12, every error the same."""
    from delta_control.model.compiled import CompiledDelta, status
    from delta_control.model.fastpath import FastDelta
    assert isinstance(ROBOT.fast, CompiledDelta), status()        # make venv installs numba: compiled here
    ref = FastDelta(ROBOT.params)
    rng = np.random.default_rng(11)
    p = usable_grid(6)
    v, a, f = rng.normal(0, 3.0, p.shape), rng.normal(0, 80.0, p.shape), rng.normal(0, 20.0, p.shape)
    for i in range(len(p)):
        x, y, z = p[i].tolist()
        got, want = ROBOT.fast.inverse_dynamics(p[i], v[i], a[i], f[i]), ref.inverse_dynamics(p[i], v[i], a[i], f[i])
        assert np.abs(np.array(got) - np.array(want)).max() <= 1e-12 * max(1.0, np.abs(np.array(want)).max())
        assert np.abs(np.array(ROBOT.fast.ik(x, y, z)) - np.array(ref.ik(x, y, z))).max() <= 1e-12
        th = ref.ik(x, y, z)
        assert np.abs(np.array(ROBOT.fast.fk(*th)) - np.array(ref.fk(*th))).max() <= 1e-12
    for bad in ((0.0, 0.0, 0.9), (0.5, 0.0, 0.3)):                   # unreachable: the same words
        for m in (ROBOT.fast, ref):
            with pytest.raises(WorkspaceError) as e:
                m.ik(*bad)
            with pytest.raises(WorkspaceError) as e2:
                m.inverse_dynamics(bad, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        assert str(e.value) == str(e2.value) and "unreachable by leg" in str(e.value)


def test_without_numba_the_python_path_runs_and_says_so():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", "from delta_control.model.robot import DeltaRobot; "
                        "from delta_control.model.compiled import status; "
                        "print(type(DeltaRobot().fast).__name__, '|', status())"],
                       env={**__import__("os").environ, "DELTA_CONTROL_JIT": "0"}, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "FastDelta | DELTA_CONTROL_JIT=0: the model runs on its Python path"


# ------------------------------------------------------------------ workspace and bad input
def test_unreachable_point_raises_clear_error_single_and_batch():
    far = np.array([0.0, 0.0, 0.9])
    with pytest.raises(WorkspaceError, match="unreachable"):
        ROBOT.inverse_kinematics(far)
    with pytest.raises(WorkspaceError, match="1 of 3 samples"):
        ROBOT.inverse_dynamics(np.array([[0, 0, 0.3], far, [0, 0, 0.35]]), np.zeros((3, 3)), np.zeros((3, 3)))
    r = ROBOT.inverse_dynamics(np.array([[0, 0, 0.3], far]), np.zeros((2, 3)), np.zeros((2, 3)),
                               full=True, strict=False)
    assert r.valid.tolist() == [True, False]
    assert ROBOT.workspace_check(far) == (1, "unreachable")


def test_nan_and_bad_shapes_are_rejected():
    with pytest.raises(WorkspaceError):
        ROBOT.inverse_dynamics(np.array([np.nan, 0, 0.3]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        ROBOT.inverse_kinematics(np.zeros(4))
    code, reasons = ROBOT.workspace_check(np.array([[np.inf, 0, 0.3], [0, 0, 0.32]]))
    assert reasons == ["not_finite", "ok"]


def test_singularity_measures_vanish_at_the_boundaries():
    # serial: arm and rod aligned at the edge of the reachable volume; approach it along z
    zs = np.r_[np.linspace(0.3, 0.55, 100), np.linspace(0.55, 0.57, 4000)]
    p = np.c_[np.zeros_like(zs), np.zeros_like(zs), zs]
    serial, parallel = ROBOT.singularity(p)
    reach = np.isfinite(serial)
    assert serial[reach][-1] < 0.1 * serial[reach][0]
    inside_margin = reach & (serial < P.serial_margin)
    assert inside_margin.any()
    assert not ROBOT.in_workspace(p[inside_margin]).any()
    assert ROBOT.in_workspace(p[reach & (serial > P.serial_margin)]).all()
    # parallel: rods coplanar - found by a grid search, high and far off-centre
    p_par = np.array([0.2375, 0.3125, 0.1])
    s_par, q_par = ROBOT.singularity(p_par)
    s_c, q_c = ROBOT.singularity(np.array([0.0, 0.0, 0.35]))
    rods = ROBOT.jacobian(p_par) * 0  # reachable: no error raised
    assert q_par < 1e-3 * q_c and s_par > 0.05
    assert not ROBOT.in_workspace(p_par)


@pytest.mark.parametrize("kind", [np.array, list, tuple, lambda x: np.array(x, dtype=np.float32)])
def test_one_sample_in_any_form_gives_the_batch_answer(kind):
    rng = np.random.default_rng(11)
    p = usable_grid(5)[:4]
    v, a = rng.normal(0, 2.0, p.shape), rng.normal(0, 50.0, p.shape)
    tau_b = ROBOT.inverse_dynamics(p, v, a)
    th_b = ROBOT.inverse_kinematics(p)
    tol = 1e-4 if kind not in (np.array, list, tuple) else 1e-9        # float32 input rounds the point
    for i in range(len(p)):
        assert np.allclose(ROBOT.inverse_dynamics(kind(p[i]), kind(v[i]), kind(a[i])), tau_b[i], rtol=tol, atol=tol)
        assert np.allclose(ROBOT.inverse_kinematics(kind(p[i])), th_b[i], atol=tol)
    bad = p[0].copy()
    bad[1] = np.inf
    with pytest.raises(WorkspaceError, match="non-finite"):
        ROBOT.inverse_dynamics(kind(bad), kind(v[0]), kind(a[0]))
    for k in range(3):                       # a NaN velocity or acceleration component is caught too
        vb, ab = v[0].copy(), a[0].copy()
        vb[k] = np.nan
        ab[k] = -np.inf
        for args in ((p[0], vb, a[0]), (p[0], v[0], ab)):
            with pytest.raises(WorkspaceError, match="non-finite"):
                ROBOT.inverse_dynamics(*(kind(x) for x in args))
    with pytest.raises(WorkspaceError, match="non-finite"):
        ROBOT.inverse_kinematics(kind(bad))
