"""The simulated robot behind its servo drives (no ROS): open-loop fidelity, free motion,
determinism, watchdog and brake, command validation, drive effects."""
import math

import numpy as np
import pytest

from delta_control.model.robot import DeltaRobot
from delta_control.sim.servo_sim import DISABLED, ENABLED, FAULT, STOPPING, DeltaSim, DriveConfig
from delta_control.control.trajectory import paper_line

ROBOT = DeltaRobot()
P = ROBOT.params


def drive_open_loop(variant, axis):
    tr = paper_line(axis, center=P.home)
    p0 = tr.sample(np.array([0.0]))[0][0]
    sim = DeltaSim(P, variant, DriveConfig.ideal(command_timeout=1.0), home=p0)
    assert sim.enable()[0]
    n = int(round(tr.duration / sim.period)) + 25
    T = (np.arange(n) + 0.5) * sim.period          # torque held over a period: sample its midpoint
    p, v, a = tr.sample(T)
    want = tr.sample((np.arange(n) + 1) * sim.period)[0]
    err, closure = 0.0, 0.0
    for k in range(n):
        sim.command(ROBOT.inverse_dynamics(p[k], v[k], a[k]))
        sim.step()
        err = max(err, np.linalg.norm(sim.platform_position() - want[k]))
        closure = max(closure, sim.closure_error())
    return err, closure


@pytest.mark.parametrize("axis", ["x", "y"])
def test_open_loop_inverse_dynamics_follows_the_7ms_line(axis):
    err, closure = drive_open_loop("simplified", axis)
    assert err <= 0.5e-3, f"open-loop path error {err * 1e3:.3f} mm"
    assert closure <= 0.05e-3


def test_full_chain_stays_closed_at_7ms():
    _, closure = drive_open_loop("full", "x")
    assert closure <= 0.05e-3


def test_free_motion_matches_model_forward_dynamics():
    """Brake released, a constant torque: the first 3 ms match M^-1 (tau - h) integrated by RK4."""
    sim = DeltaSim(P, "simplified", DriveConfig.ideal(command_timeout=1.0))
    th0, _ = sim.joint_state_true()
    tau = np.array([2.0, -1.0, 0.5])
    sim.enable()
    for _ in range(15):
        sim.command(tau)
        sim.step()
    th_sim, thd_sim = sim.joint_state_true()

    def f(x):
        return np.r_[x[3:], ROBOT.forward_dynamics(x[:3], x[3:], tau)]
    x, h = np.r_[th0, 0, 0, 0], 1e-5
    for _ in range(int(round(15 * sim.period / h))):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    moved = np.abs(x[:3] - th0)
    assert moved.min() > 3e-5                                    # it really moved
    # semi-implicit Euler over n = 30 substeps overshoots x by a factor (1 + 1/n): 3.3 %
    assert np.abs(th_sim - x[:3]).max() < 0.05 * moved.max()
    assert np.abs(thd_sim - x[3:]).max() < 0.01 * np.abs(x[3:]).max()


def test_initial_acceleration_equals_model_forward_dynamics():
    """MuJoCo's constrained qacc at rest = M^-1 (tau - h); the residual is the constraints' softness."""
    import mujoco
    sim = DeltaSim(P, "simplified", DriveConfig.ideal(command_timeout=1.0))
    tau = np.array([2.0, -1.0, 0.5])
    sim.enable()
    sim.command(tau)                 # the brakes release with the first command after enable
    sim.data.ctrl[:3] = tau
    mujoco.mj_forward(sim.model, sim.data)
    th, thd = sim.joint_state_true()
    want = ROBOT.forward_dynamics(th, thd, tau)
    got = sim.data.qacc[sim.mj.arm_v]
    assert np.abs(got - want).max() < 1e-3 * np.abs(want).max()


def run_commands(seed):
    rng = np.random.default_rng(seed)
    sim = DeltaSim(P, "full", DriveConfig())
    sim.enable()
    g = ROBOT.inverse_dynamics(np.array(P.home), np.zeros(3), np.zeros(3))
    out = []
    for _ in range(200):
        sim.command(g + rng.normal(0, 0.5, 3))
        fb = sim.step()
        out.append(fb.position + fb.velocity + fb.effort)
    return np.array(out)


def test_lockstep_is_bit_identical():
    a, b = run_commands(7), run_commands(7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, run_commands(8))


def test_watchdog_trips_brakes_and_needs_reset():
    sim = DeltaSim(P, "full", DriveConfig(command_timeout=0.010))
    sim.enable()
    g = ROBOT.inverse_dynamics(np.array(P.home), np.zeros(3), np.zeros(3))
    for _ in range(20):
        sim.command(g)
        sim.step()
    assert sim.drives.state == ENABLED
    t_last = sim.t - sim.period
    while sim.drives.state == ENABLED:          # the stream stops
        sim.step()
        assert sim.t - t_last < 0.0105 + 2 * sim.period
    assert sim.drives.state == FAULT and "timeout" in sim.drives.fault_reason
    detected = sim.drives.fault_time - t_last
    assert 0.010 <= detected <= 0.010 + sim.period + 1e-9
    q_fault, _ = sim.joint_state_true()
    for _ in range(500):                         # 0.1 s: the brake holds against gravity
        sim.step()
    assert np.abs(sim.joint_state_true()[0] - q_fault).max() < 1e-3
    assert sim.step().effort == [0.0, 0.0, 0.0]
    ok, msg = sim.enable()
    assert not ok and "reset" in msg
    assert sim.reset()[0] and sim.drives.state == DISABLED
    assert sim.enable()[0] and sim.drives.state == ENABLED


def test_coast_on_fault_lets_the_arms_fall():
    sim = DeltaSim(P, "full", DriveConfig(command_timeout=0.002, fault_action="coast"))
    sim.enable()
    q0, _ = sim.joint_state_true()
    for _ in range(300):
        sim.step()
    assert sim.drives.state == FAULT
    assert np.abs(sim.joint_state_true()[0] - q0).max() > 0.01


def test_disabled_drives_hold_on_the_brake():
    sim = DeltaSim(P, "full", DriveConfig())
    q0, _ = sim.joint_state_true()
    for _ in range(1000):
        sim.step()
    assert sim.drives.state == DISABLED
    assert np.abs(sim.joint_state_true()[0] - q0).max() < 1e-4


@pytest.mark.parametrize("bad", [[1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [math.nan, 0, 0], [0, math.inf, 0], "abc", None])
def test_bad_commands_are_rejected_counted_not_applied(bad):
    sim = DeltaSim(P, "simplified", DriveConfig.ideal())
    sim.enable()
    sim.command([1.0, 1.0, 1.0])
    assert sim.command(bad) is False
    assert sim.drives.rejected == 1 and sim.drives.last_reject
    fb = sim.step()
    assert fb.effort == [1.0, 1.0, 1.0]        # the last valid command is still the one applied


def test_torque_limit_current_lag_and_delay():
    cfg = DriveConfig(torque_limit=5.0, current_lag=1e-3, transport_delay=4e-4, encoder_counts=0,
                      velocity_filter=0.0, command_timeout=1.0)
    sim = DeltaSim(P, "simplified", cfg)
    sim.enable()
    eff = []
    for _ in range(30):
        sim.command([10.0, -2.0, 0.0])
        eff.append(sim.step().effort)
    eff = np.array(eff)
    assert (np.abs(eff) <= 5.0 + 1e-12).all() and sim.drives.saturated > 0
    assert eff[0, 0] == 0.0 and eff[1, 0] == 0.0      # 2 periods of dead time
    k = np.arange(1, 29)
    expect = 5.0 * (1 - np.exp(-k * sim.period / 1e-3))
    assert np.allclose(eff[2:, 0], expect, rtol=1e-12)


def test_encoder_quantisation_and_velocity_estimate():
    cfg = DriveConfig(encoder_counts=4096, gear_ratio=25.0, current_lag=0.0, command_timeout=1.0)
    sim = DeltaSim(P, "simplified", cfg)
    sim.enable()
    res = 2 * math.pi / (4096 * 25.0)
    for _ in range(100):
        sim.command([3.0, 3.0, 3.0])
        fb = sim.step()
    q, qd = sim.joint_state_true()
    assert np.allclose(np.array(fb.position) / res, np.round(np.array(fb.position) / res), atol=1e-9)
    assert np.abs(np.array(fb.position) - q).max() <= res / 2 + 1e-12
    assert np.abs(np.array(fb.velocity) - qd).max() < 0.05 * np.abs(qd).max()


def test_payload_change_changes_the_gravity_load():
    sims = []
    for payload in (0.5, 1.5):
        sim = DeltaSim(P, "simplified", DriveConfig.ideal(command_timeout=1.0))
        sim.set_payload(payload)
        sim.enable()
        g = ROBOT.inverse_dynamics(np.array(P.home), np.zeros(3), np.zeros(3))   # model assumes 0.5 kg
        for _ in range(50):
            sim.command(g)
            sim.step()
        sims.append(sim.platform_position()[2] - P.home[2])
    assert abs(sims[0]) < 1e-6          # the model's payload: gravity exactly compensated
    assert sims[1] > 1e-4               # 1 kg more sags down (+z)
    with pytest.raises(ValueError):
        sims and DeltaSim(P, "simplified").set_payload(-1.0)


def test_reading_feedback_has_no_side_effects():
    """Regression: the velocity estimator once advanced on every read, so a second read in the
    same period saw zero motion and the estimate collapsed (the closed loop went unstable)."""
    a = DeltaSim(P, "simplified", DriveConfig(command_timeout=1.0))
    b = DeltaSim(P, "simplified", DriveConfig(command_timeout=1.0))
    for s in (a, b):
        s.enable()
    for _ in range(40):
        for s in (a, b):
            s.command([2.0, 2.0, 2.0])
            s.step()
        for _ in range(3):
            b.feedback()
    assert a.feedback().velocity == b.feedback().velocity
    assert abs(a.feedback().velocity[0] - a.joint_state_true()[1][0]) < 0.05 * abs(a.joint_state_true()[1][0])


# ------------------------------------------------------------------ stops the drives make on their own
def spin_up(sim, tau, speed):
    """Enable and command `tau` until some joint runs at `speed` rad/s (true)."""
    assert sim.enable()[0]
    for _ in range(2000):
        sim.command(tau)
        sim.step()
        if np.abs(sim.joint_state_true()[1]).max() >= speed:
            return
    raise AssertionError("never reached the speed")


def run_until(sim, cond, n=5000):
    """Step until cond(); the true joint speeds of every period on the way."""
    v = []
    for _ in range(n):
        sim.step()
        v.append(sim.joint_state_true()[1].copy())
        if cond():
            return np.array(v)
    raise AssertionError("condition never met")


LIGHTEST = min(np.linalg.eigvalsh(ROBOT.mass_matrix(ROBOT.inverse_kinematics(np.array(P.home)))))


def test_a_disable_at_speed_is_a_quick_stop_on_the_ramp_then_the_brakes():
    sim = DeltaSim(P, "full", DriveConfig())
    spin_up(sim, (40.0, -40.0, 40.0), 10.0)
    v0 = np.abs(sim.joint_state_true()[1]).max()
    ok, msg = sim.disable()
    assert ok and "quick stop" in msg and sim.drives.state == STOPPING and not sim.drives.brake_engaged
    v = run_until(sim, lambda: sim.drives.state == DISABLED)
    a = sim.drives.cfg.quick_stop_deceleration
    assert a == P.max_acceleration
    decel = np.abs(np.diff(v, axis=0)).max() / sim.period
    assert decel < 1.15 * a                                  # the ramp, not a lock
    assert len(v) * sim.period <= v0 / a + 0.02 + 0.002       # ramp + settle, bounded
    assert sim.drives.brake_engaged and np.abs(v[-1]).max() < 0.3
    q1 = sim.joint_state_true()[0]
    for _ in range(500):
        sim.step()
    assert np.abs(sim.joint_state_true()[0] - q1).max() < 1e-3   # then the brakes hold


def test_a_command_timeout_is_a_quick_stop_and_bounded_by_what_60_nm_can_do_in_it():
    sim = DeltaSim(P, "full", DriveConfig())
    assert sim.drives.cfg.command_timeout == 0.005
    assert sim.enable()[0]
    sim.command((60.0, 60.0, 60.0))                          # the worst held torque, then silence
    v = run_until(sim, lambda: sim.drives.state == FAULT)
    assert "command timeout" in sim.drives.fault_reason
    # 60 N m on the lightest inertia for the timeout: the figure README gives
    bound = 60.0 * (0.005 + 2 * sim.period) / LIGHTEST
    assert np.abs(v).max() <= bound
    assert sim.drives.stopping and not sim.drives.brake_engaged
    run_until(sim, lambda: not sim.drives.stopping)
    assert sim.drives.state == FAULT and sim.drives.brake_engaged


def test_overspeed_faults_the_drives_into_a_quick_stop():
    sim = DeltaSim(P, "full", DriveConfig(overspeed=8.0, command_timeout=1.0))
    assert sim.enable()[0]
    while sim.drives.state == ENABLED:
        sim.command((40.0, -40.0, 40.0))
        sim.step()
    assert sim.drives.state == FAULT and "overspeed" in sim.drives.fault_reason
    assert np.abs(sim.joint_state_true()[1]).max() < 8.0 * 1.2
    assert sim.drives.stopping
    v = run_until(sim, lambda: not sim.drives.stopping)
    assert np.abs(v[-1]).max() < 0.3 and sim.drives.brake_engaged
    assert not sim.enable()[0] and sim.reset()[0]


def test_the_brake_holds_up_to_its_torque_and_slips_above_it():
    hold = DeltaSim(P.with_payload(P.max_payload), "full", DriveConfig(brake_torque=30.0))
    slip = DeltaSim(P.with_payload(P.max_payload), "full", DriveConfig(brake_torque=0.5))
    q0 = hold.joint_state_true()[0]
    for sim in (hold, slip):
        for _ in range(1000):
            sim.step()
    assert hold.drives.brake_engaged and slip.drives.brake_engaged
    assert np.abs(hold.joint_state_true()[0] - q0).max() < 1e-4
    assert np.abs(slip.joint_state_true()[0] - q0).max() > 0.01        # gravity (2.3 N m) beats a 0.5 N m brake


def test_a_brake_engaged_at_speed_stops_the_arm_over_a_distance_not_at_once():
    # drives too weak to brake (1 N m): the quick stop's settle runs out and the brakes stop the arm
    sim = DeltaSim(P, "full", DriveConfig(command_timeout=1.0))
    spin_up(sim, (40.0, -40.0, 40.0), 10.0)
    sim.drives.cfg = DriveConfig(torque_limit=1.0, command_timeout=1.0).for_robot(P)
    sim.disable()
    run_until(sim, lambda: sim.drives.brake_engaged)
    q0, v0 = sim.joint_state_true()
    assert np.abs(v0).max() > 2.0
    v = run_until(sim, lambda: np.abs(sim.joint_state_true()[1]).max() < 1e-3)
    decel = np.abs(np.diff(np.vstack([v0, v]), axis=0)).max() / sim.period
    assert np.abs(sim.joint_state_true()[0] - q0).max() > 1e-3          # it slid
    assert decel < 2.0 * 30.0 / LIGHTEST                                 # finite torque, not a lock
