"""Controller core in deterministic lockstep with the simulated robot (no ROS)."""
import math

import numpy as np
import pytest

from delta_control.closed_loop.lockstep import prepare_cartesian, prepare_goal, reset, submit_cartesian, submit_goal, submit_joint
from delta_control.control.controller_config import ControllerConfig
from delta_control.control.admission import sample_index
from delta_control.control.core import ControllerCore
from delta_control.shared.states import FAULT, HOLD, IDLE, TRACKING
from delta_control.control.supervision import SupervisionLimits
from delta_control.closed_loop.lockstep import LockstepRunner
from delta_control.model.robot import DeltaRobot
from delta_control.control.pid import JointPID, PidGains
from delta_control.sim.servo_sim import DeltaSim, DriveConfig
from delta_control.control.trajectory import paper_line

ROBOT = DeltaRobot()
P = ROBOT.params


def make(mode="pid_ff", home=None, variant="full", drive=DriveConfig(), **cfg):
    sim = DeltaSim(P, variant, drive, home=home)
    core = ControllerCore(ROBOT, ControllerConfig(mode=mode, **cfg))
    run = LockstepRunner(sim, core)
    assert run.enable()[0]
    run.run(50)
    return sim, core, run


def track(mode, axis="x"):
    tr = paper_line(axis, center=P.home)
    t, p, v, a = tr.sample_uniform(1000)
    sim, core, run = make(mode, home=p[0])
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert ok, msg
    i0 = len(run.log.t)
    run.run_until_idle(5000)
    L = run.log.arrays()
    e = np.linalg.norm(L["p"][i0:] - L["p_des"][i0:], axis=1)
    return float(np.sqrt(np.mean(e ** 2))), float(e.max()), core, sim


# ------------------------------------------------------------------ PID unit behaviour
def test_pid_integral_does_not_wind_up_in_saturation():
    g = PidGains(p=100.0, i=1000.0, d=0.0, i_clamp=50.0, u_clamp=5.0, d_filter=0.0)
    pid = JointPID((g, g, g), 2e-4)
    for _ in range(5000):
        u = pid.update((1.0, 1.0, 1.0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert u == [5.0, 5.0, 5.0]
    assert max(pid.integ) < 1.0       # without the conditional integration it would sit at 50 N m
    # the error reverses: the output leaves saturation at once
    u = pid.update((-0.05, -0.05, -0.05), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert u[0] < 0


def test_the_compiled_pid_equals_its_python_path_to_1e_12_through_saturation_gain_changes_and_resets():
    """pid3 compiled by numba (the loop's) and the same function in CPython (the reference):
    random references and measurements, both clamps hit, new gains and a bumpless reset between
    ticks - every torque and the state within 1e-12."""
    from delta_control.control.pid import status
    rng = np.random.default_rng(5)
    g = (PidGains(3000.0, 60000.0, 20.0, 20.0, 60.0, 2e-4), PidGains(800.0, 9000.0, 5.0, 4.0, 15.0, 0.0),
         PidGains(3000.0, 60000.0, 20.0, 20.0, 60.0, 1e-3))
    fast, ref = JointPID(g, 2e-4), JointPID(g, 2e-4, compiled=False)
    assert fast.compiled and not ref.compiled, status()        # make venv installs numba: compiled here
    saturated = 0
    for k in range(6000):
        if k == 2000:
            for p_ in (fast, ref):
                p_.set_gains(tuple(PidGains(x.p * 1.5, x.i, x.d, x.i_clamp * 0.5, x.u_clamp, x.d_filter) for x in g))
        if k == 4000:
            for p_ in (fast, ref):
                p_.reset(v_meas=(0.3, -0.2, 0.1), integral=(5.0, -50.0, 1.0))
        qr, vr = rng.normal(0, 0.5, 3), rng.normal(0, 4.0, 3)
        q, v = qr + rng.normal(0, 0.02 if k % 500 else 0.5, 3), rng.normal(0, 4.0, 3)
        a, b = fast.update(qr, vr, q, v), ref.update(qr, vr, q, v)
        assert np.abs(np.array(a) - np.array(b)).max() <= 1e-12 * max(1.0, np.abs(b).max())
        saturated += any(abs(x) >= c.u_clamp for x, c in zip(b, fast.g))
    assert np.abs(np.array(fast.integ) - np.array(ref.integ)).max() <= 1e-12
    assert np.abs(np.array(fast.vf) - np.array(ref.vf)).max() <= 1e-12
    assert saturated > 100                                      # the clamps were exercised


def test_without_numba_the_pid_runs_on_its_python_path_and_says_so():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "delta_control.control.pid"],
                       env={**__import__("os").environ, "DELTA_CONTROL_JIT": "0"}, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[pid] DELTA_CONTROL_JIT=0: the PID runs on its Python path"


def test_pid_derivative_acts_on_measurement_no_kick():
    g = PidGains(p=0.0, i=0.0, d=10.0, i_clamp=1.0, u_clamp=100.0, d_filter=1e-3)
    pid = JointPID((g, g, g), 2e-4)
    u = pid.update((1.0, 1.0, 1.0), (0, 0, 0), (0, 0, 0), (0, 0, 0))   # set-point step
    assert u == [0.0, 0.0, 0.0]
    u = pid.update((1.0, 1.0, 1.0), (0, 0, 0), (0, 0, 0), (1.0, 1.0, 1.0))   # measured motion
    assert u[0] < 0 and u[0] > -10.0                                        # filtered


def test_bumpless_enable_and_hold_keeps_the_arms_up():
    sim, core, run = make()
    assert core.state == HOLD
    p0 = sim.platform_position()
    run.run(5000)                                   # 1 s
    assert np.linalg.norm(sim.platform_position() - p0) < 0.05e-3
    L = run.log.arrays()
    g = ROBOT.inverse_dynamics(np.array(P.home), np.zeros(3), np.zeros(3))
    assert np.allclose(L["tau"][0], g, atol=0.5)   # first command = gravity, not zero


# ------------------------------------------------------------------ closed-loop tracking (the paper's lines)
@pytest.mark.parametrize("axis", ["x", "y"])
def test_pid_ff_tracks_the_7ms_line_and_beats_pid_5x(axis):
    rms_ff, max_ff, core, sim = track("pid_ff", axis)
    rms_pid, _, _, _ = track("pid", axis)
    assert rms_ff <= 0.5e-3
    assert rms_pid >= 5 * rms_ff
    assert core.state == HOLD                      # ends holding the last point
    end = paper_line(axis, center=P.home).end
    assert np.linalg.norm(sim.platform_position() - end) < 0.5e-3


def test_computed_torque_tracks_the_line():
    rms, mx, _, _ = track("computed_torque", "x")
    assert rms <= 0.5e-3 and mx < 1.5e-3


def test_step_response_of_a_goal_move_settles():
    sim, core, run = make()
    goal = np.array(P.home) + np.array([0.03, -0.02, 0.02])
    ok, msg = submit_goal(core, goal, now=sim.t)
    assert ok, msg
    run.run_until_idle(20000)
    run.run(500)
    assert core.state == HOLD
    assert np.linalg.norm(sim.platform_position() - goal) < 0.05e-3


def test_disturbance_rejection_payload_picked_up():
    sim, core, run = make()
    p0 = sim.platform_position()
    sim.set_payload(P.payload + 1.0)                 # 1 kg more than the model assumes
    run.run(250)
    sag = np.linalg.norm(sim.platform_position() - p0)
    run.run(5000)
    assert sag < 1.0e-3                               # stiff: < 1 mm peak deviation
    assert np.linalg.norm(sim.platform_position() - p0) < 0.05e-3   # integral removes it


# ------------------------------------------------------------------ validation: every rejection leaves the robot holding
def line_points():
    t, p, v, a = paper_line("x", center=P.home).sample_uniform(1000)
    return t, p, v, a


def rejected(core, sim, *args, **kw):
    before = core.state
    ok, msg = submit_cartesian(core, *args, now=sim.t, **kw)
    assert not ok and msg.startswith("rejected")
    assert core.state == before
    return msg


def test_rejections_name_the_problem_and_nothing_moves():
    t, p, v, a = line_points()
    sim, core, run = make(home=p[0], auto_approach=False)
    p_bad = p.copy(); p_bad[10, 1] = np.nan
    assert "NaN" in rejected(core, sim, t, p_bad, v, a)
    t_bad = t.copy(); t_bad[5] = t_bad[4]
    assert "increase strictly" in rejected(core, sim, t_bad, p, v, a)
    assert "empty" in rejected(core, sim, np.array([]), np.zeros((0, 3)))
    assert "shape" in rejected(core, sim, t, p[:, :2])
    assert "shape" in rejected(core, sim, t, p, v[:-1], a)
    far = p + np.array([0.0, 0.0, 0.3])
    assert "from the current reference" in rejected(core, sim, t, far, v, a)
    # out of the workspace (start ok, path leaves it)
    ts = np.linspace(0.0, 2.0, 201)
    out = np.repeat(p[:1], len(ts), 0)
    out[:, 2] += 0.4 * (1 - np.cos(np.pi * ts / 2.0)) / 2          # slowly down, past the reach
    assert "not usable" in rejected(core, sim, ts, out)
    # too fast for the limits: the same line in half the time
    assert "exceeds" in rejected(core, sim, t / 2, p, v * 2, a * 4)
    p0 = sim.platform_position()
    run.run(500)
    assert core.state == HOLD and np.linalg.norm(sim.platform_position() - p0) < 0.05e-3


def test_predicted_torque_beyond_the_drive_limit_is_rejected():
    t, p, v, a = line_points()
    sim, core, run = make(home=p[0], torque_limit=30.0)
    msg = rejected(core, sim, t, p, v, a)
    assert "predicted feedforward torque" in msg and "joint" in msg


def test_singularity_margin_is_enforced():
    sim, core, run = make()
    ok, msg = submit_goal(core, [0.0, 0.0, 0.566], now=sim.t)     # arm and rod nearly aligned
    assert not ok and ("serial_singularity" in msg or "unreachable" in msg)


def test_far_start_from_hold_gets_an_approach_move():
    t, p, v, a = line_points()
    sim, core, run = make()                                     # at home, 0.26 m from the line start
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert ok and "approach" in msg
    run.run_until_idle(40000)
    assert np.linalg.norm(sim.platform_position() - p[-1]) < 0.5e-3


def test_preemption_continues_smoothly_or_is_refused():
    t, p, v, a = line_points()
    sim, core, run = make(home=p[0])
    assert submit_cartesian(core, t, p, v, a, now=sim.t)[0]
    run.run(200)                                                # 40 ms in, moving at ~4 m/s
    # a trajectory that does not continue the motion is refused; the running one goes on
    msg = submit_cartesian(core, t[:50], np.repeat(sim.platform_position()[None], 50, 0), now=sim.t)[1]
    assert "rejected" in msg and core.state == TRACKING
    # a goal cannot blend from 4 m/s within goal.max_velocity 0.5: rejected with the reason, the line goes on
    ok, msg = submit_goal(core, np.array(P.home), now=sim.t)
    assert not ok and "goal.max_velocity 0.5" in msg and core.state == TRACKING, msg
    run.run_until_idle(40000)
    # a goal preempting a goal move blends from the current reference state (p, v, a), within its
    # own limits and with no jump in the command
    assert submit_goal(core, np.array(P.home) + [0.05, 0.0, 0.0], now=sim.t)[0]
    run.run(100)
    tau_before = np.array(core.command.last_tau)
    ok, msg = submit_goal(core, np.array(P.home) + [0.0, 0.05, -0.03], now=sim.t)
    assert ok and core.state == TRACKING, msg
    ref = core.ref
    run.run(1)
    assert np.abs(np.array(core.command.last_tau) - tau_before).max() < 2.0
    assert np.linalg.norm(ref.pd, axis=1).max() <= 0.5 * 1.001
    assert np.linalg.norm(ref.pdd, axis=1).max() <= 5.0 * 1.001
    run.run_until_idle(40000)
    assert np.linalg.norm(sim.platform_position() - (np.array(P.home) + [0.0, 0.05, -0.03])) < 0.5e-3


# 7 m/s along x through home, 0.35 m (the paper's 0.525 m starts within 1.4 mrad of a joint stop, which
# interpolating the joint points would overshoot)
FAST_JOINT_LINE = paper_line("x", center=P.home, length=0.35)


def _joint_line():
    """The paper's 7 m/s x line as a joint-space trajectory (what a FollowJointTrajectory client
    sends): its joint positions, rates and accelerations at 1 kHz (Eqs 4-11)."""
    from delta_control.model import kinematics as kin
    t, p, v, a = FAST_JOINT_LINE.sample_uniform(1000)
    qdd, qd, legs = kin.joint_accelerations(P, p, v, a)
    return t, legs.theta1, qd, qdd


def _hand_over(core, run, sim, ref):
    """What the node does with a validated reference: the tick installs it in the period of its
    start time (ControllerLoop.service_ops)."""
    while ref.t0 > sim.t + 0.5 * core.cfg.dt:
        run.run(1)
    return core.install(ref, sim.t)


@pytest.mark.parametrize("first_point", ["stale", "after_start"])
def test_a_preempting_joint_goal_planned_30ms_before_it_starts_continues_the_moving_reference(first_point):
    """A second client's goal during the 7 m/s joint-space line: validated against the reference
    of one instant, installed 50 ms later (start_lead) when that reference has moved ~1.5 rad on.
    Its start is the running reference's own sample at the start time, so the command does not
    jump: no FAULT, and the goal is reached.  (Its first point at t = 0 - the client's view of a
    state the reference has left - is replaced by the reference; a first point after t = 0 is
    reached from it, as JTC does.)"""
    t, q, qd, qdd = _joint_line()
    sim, core, run = make(home=FAST_JOINT_LINE.sample_uniform(1000)[1][0])             # held at the line's start
    ok, msg = submit_joint(core, t, q, qd, qdd, now=sim.t)
    assert ok, msg
    run.run(150)                                                # 30 ms into the line: ~40 rad/s on joint 1
    snap = core.snapshot()                                     # validation sees this instant ...
    q_seen = np.array(core.command.last_des[0])
    target = q_seen + np.array([0.05, -0.05, 0.02])
    start = sim.t + 0.05                                        # start_lead: 50 ms
    if first_point == "stale":
        pts, Q = np.array([0.0, 0.4]), np.vstack([q_seen, target])
    else:
        pts, Q = np.array([0.4]), target[None]
    ref = core.admit(core.admission.joint, snap, pts, Q, None, None, start, "second client's goal")
    run.run(150)                                               # ... 30 ms later the reference has moved on
    tau_before, q_ref_before = np.array(core.command.last_tau), np.array(core.command.last_des[0])
    ok, msg = _hand_over(core, run, sim, ref)
    assert ok and core.state == TRACKING, msg
    old_q = np.array(core.command.last_des[0])
    run.run(1)
    assert np.abs(np.array(core.command.last_des[0]) - old_q).max() < 0.02          # 0.2 ms at ~40 rad/s: no jump
    assert np.abs(np.array(core.command.last_tau) - tau_before).max() < 60.0        # (and no FAULT below)
    run.run_until_idle(40000)
    run.run(3000)
    assert core.state == HOLD and not any(s == FAULT for s in run.log.state), core.reason
    assert str(core.result) == "SUCCESSFUL", core.reason
    assert np.abs(np.array(sim.feedback().position) - target).max() < 0.005


@pytest.mark.parametrize("field,words", [("velocity", "velocity"), ("acceleration", "acceleration")])
def test_a_path_velocity_or_acceleration_tolerance_aborts_the_fast_joint_line_on_its_path(field, words):
    """JTC's per-joint path tolerances beyond position: a goal's velocity tolerance of 1e-6 rad/s
    (or acceleration 1e-6 rad/s^2) on the 7 m/s joint-space line, which the arm follows well in
    position, aborts it (PATH_TOLERANCE_VIOLATED) and it stops on its path without a FAULT."""
    from delta_control.control.tolerances import default_tolerances, goal_tolerances
    t, q, qd, qdd = _joint_line()
    sim, core, run = make(home=FAST_JOINT_LINE.sample_uniform(1000)[1][0])
    vals = {"velocity": (0.0, 1e-6, 0.0), "acceleration": (0.0, 0.0, 1e-6)}[field]
    tol, why = goal_tolerances(default_tolerances(core.cfg), list(P.joint_names),
                               [(n, *vals) for n in P.joint_names], [], 0.0)
    assert not why
    ref = core.admit(core.admission.joint, None, t, q, qd, qdd, sim.t, "goal with a tight path tolerance")
    ref.tolerances = tol
    assert core.install(ref, sim.t)[0]
    run.run(20)
    assert core.constraints.aborted == 1 and f"{words} " in core.reason and "path_tolerance 1e-06" in core.reason, \
        core.reason
    run.run_until_idle(40000)
    run.run(3000)
    assert core.state == HOLD and str(core.result) == "PATH_TOLERANCE_VIOLATED", core.reason
    assert not any(s == FAULT for s in run.log.state)


def test_the_same_line_with_the_default_tolerances_succeeds():
    t, q, qd, qdd = _joint_line()
    sim, core, run = make(home=FAST_JOINT_LINE.sample_uniform(1000)[1][0])
    assert submit_joint(core, t, q, qd, qdd, now=sim.t)[0]
    run.run_until_idle(40000)
    run.run(3000)
    assert core.constraints.aborted == 0 and str(core.result) == "SUCCESSFUL", core.reason


def test_a_preemption_whose_reference_was_replaced_meanwhile_is_refused_with_the_reason():
    t, q, qd, qdd = _joint_line()
    sim, core, run = make(home=FAST_JOINT_LINE.sample_uniform(1000)[1][0])
    assert submit_joint(core, t, q, qd, qdd, now=sim.t)[0]
    run.run(150)
    snap = core.snapshot()
    ref = core.admit(core.admission.joint, snap, np.array([0.4]), np.array(core.command.last_des[0])[None], None, None,
                     sim.t + 0.05, "planned on the line")
    # meanwhile another goal preempts the line at once
    other = core.admit(core.admission.joint, core.snapshot(), np.array([0.4]), np.array(core.command.last_des[0])[None],
                       None, None, sim.t, "another client's goal")
    assert core.install(other, sim.t)[0]
    ok, msg = _hand_over(core, run, sim, ref)
    assert not ok and "no longer runs" in msg and "another client's goal" in msg, msg
    run.run_until_idle(40000)
    assert core.state == HOLD


@pytest.mark.parametrize("ending", ["finished", "aborted"])
def test_a_preemption_planned_past_the_end_of_a_line_that_has_since_finished(ending):
    """A second client's goal validated during the fast joint line with a lead that reaches past
    the line's end (a loaded host lengthens it): by the hand-over the line has finished and HOLD
    holds its last point - the point the goal was planned from.  It starts, without a jump (the
    same step as the finish itself), and is reached.  Had the line been aborted meanwhile (HOLD
    elsewhere), the goal is refused with the reason."""
    t, q, qd, qdd = _joint_line()
    sim, core, run = make(home=FAST_JOINT_LINE.sample_uniform(1000)[1][0])
    assert submit_joint(core, t, q, qd, qdd, now=sim.t)[0]
    run.run(150)
    line = core.ref
    end = line.t0 + (line.n - 1) * core.cfg.dt
    snap = core.snapshot()
    target = q[-1] + np.array([0.05, -0.05, 0.02])
    ref = core.admit(core.admission.joint, snap, np.array([0.4]), target[None], None, None, end + 0.02,
                     "second client's goal")
    assert ref.after_tracking and np.array_equal(ref.q[0], line.q[-1])   # planned from the line's end
    if ending == "aborted":
        core.abort(sample_index(line.t0, sim.t, core.cfg.update_rate), sim.t, "an operator's stop")
    run.run_until_idle(40000)
    assert core.state == HOLD and sim.t < ref.t0
    held = np.array(core.command.last_des[0])
    ok, msg = _hand_over(core, run, sim, ref)
    if ending == "aborted":
        assert not ok and "validated while TRACKING but the controller is now HOLD" in msg, msg
        return
    assert ok and core.state == TRACKING, msg
    run.run(1)
    assert np.abs(np.array(core.command.last_des[0]) - held).max() < 1e-6             # no jump
    run.run_until_idle(40000)
    run.run(3000)
    assert str(core.result) == "SUCCESSFUL" and not any(s == FAULT for s in run.log.state), core.reason
    assert np.abs(np.array(sim.feedback().position) - target).max() < 0.005


def test_stale_feedback_faults_and_reset_reseeds():
    sim, core, run = make(feedback_timeout=0.010)
    fb = sim.feedback()
    assert core.tick(sim.t + 0.005, fb.position, fb.velocity, fb.t) is not None
    assert core.tick(sim.t + 0.011, fb.position, fb.velocity, fb.t) is None
    assert core.state == FAULT and "stale feedback" in core.reason
    assert core.tick(sim.t + 0.012, fb.position, fb.velocity, sim.t + 0.012) is None   # latched
    ok, _ = submit_goal(core, np.array(P.home), now=sim.t)
    assert not ok
    ok, msg = reset(core, sim.t, fb.position, fb.velocity)
    assert ok and core.state == HOLD and core.command.hold_q == tuple(fb.position)


def test_idle_and_fault_never_command():
    core = ControllerCore(ROBOT, ControllerConfig())
    assert core.state == IDLE and core.tick(0.0, [0, 0, 0], [0, 0, 0], 0.0) is None


@pytest.mark.parametrize("kw,match", [(dict(mode="bang"), "mode"), (dict(update_rate=5000, dynamics_rate=3000), "divide"),
                                      (dict(feedback_timeout=-1.0), "feedback_timeout"), (dict(torque_margin=2.0), "torque_margin")])
def test_bad_config_is_named(kw, match):
    with pytest.raises(ValueError, match=match):
        ControllerConfig(**kw)


# ------------------------------------------------------------------ safety in the core (issue "Safety first")
def test_a_trajectory_that_does_not_end_at_rest_is_rejected():
    sim, core, run = make()
    t = np.array([0.0, 0.1, 0.2])
    p = np.array(P.home) + np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    v = np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0, 0]])            # still moving at its end
    ok, msg = submit_cartesian(core, t, p, v, now=sim.t)
    assert not ok and "not at rest" in msg and "constraints.stopped_velocity_tolerance" in msg
    assert "allow_nonzero_velocity_at_trajectory_end is false" in msg
    q = np.array(core.command.hold_q)
    ok, msg = submit_joint(core, t, np.vstack([q, q + 0.01, q + 0.02]), np.array([[0, 0, 0], [0.1] * 3, [0.1] * 3]), now=sim.t)
    assert not ok and "not at rest" in msg
    assert core.state == HOLD


def test_drives_that_leave_enabled_fault_the_controller_and_a_stale_target_is_dropped():
    from delta_control.shared.states import STARTING, DriveReport, DriveState
    sim, core, run = make()
    t, p, v, a = paper_line("x").sample_uniform(1000)
    ref = prepare_goal(core, np.array(P.home) + [0.01, 0, 0], start=sim.t)     # validated now ...
    sim.disable()                                                             # ... drives off behind its back
    run.run(1)
    assert core.state == FAULT and "drives disabled" in core.reason
    fb = sim.feedback()
    core.set_drives(DriveReport(DriveState.DISABLED, "", True))
    assert reset(core, sim.t, fb.position, fb.velocity)[0] and core.state == STARTING   # not HOLD yet
    sim.enable()
    run.run(2)
    assert core.state == HOLD
    ok, msg = core.install(ref, sim.t)                                        # ... and installed after the reset
    assert not ok and "validated before" in msg and core.state == HOLD


def test_drives_that_never_confirm_fault_the_enable():
    from delta_control.shared.states import STARTING
    sim = DeltaSim(P, "full", DriveConfig())
    core = ControllerCore(ROBOT, ControllerConfig(drive_enable_timeout=0.05))
    fb = sim.feedback()
    assert core.enable(sim.t, fb.position, fb.velocity)[0] and core.state == STARTING
    for k in range(400):                       # 80 ms of ticks; the drives never report
        tau = core.tick(k * 2e-4, fb.position, fb.velocity, k * 2e-4)
        if core.state == FAULT:
            break
        assert tau is not None                 # STARTING commands the hold torque
    assert core.state == FAULT and "not enabled for this controller" in core.reason


def test_a_report_made_before_the_enable_confirms_nothing():
    """Over DDS the drives' report can arrive seconds late (a stalled controller): an "enabled"
    made before the enable is no confirmation; one made at or after it is."""
    from delta_control.shared.states import STARTING, DriveReport, DriveState
    sim = DeltaSim(P, "full", DriveConfig())
    core = ControllerCore(ROBOT, ControllerConfig())
    fb = sim.feedback()
    t_en = 1.0
    core.set_drives(DriveReport(DriveState.ENABLED, "", True, made=t_en - 0.3))      # from before a stall
    assert core.enable(t_en, fb.position, fb.velocity)[0] and core.state == STARTING
    core.tick(t_en + 2e-4, fb.position, fb.velocity, t_en + 2e-4)
    assert core.state == STARTING
    core.set_drives(DriveReport(DriveState.ENABLED, "", True, made=t_en + 2e-4))
    core.tick(t_en + 4e-4, fb.position, fb.velocity, t_en + 4e-4)
    assert core.state == HOLD
    assert DriveReport(DriveState.ENABLED, "", True, made=0.0) == DriveReport(DriveState.ENABLED, "", True, made=5.0)

def test_enable_outside_the_usable_workspace_retreats_into_it_without_a_jump():
    start = np.array([0.0, 0.0, 0.5616])                       # arms nearly stretched, inside the stops
    from delta_control.model.kinematics import REASONS, workspace_check
    assert REASONS[workspace_check(P, start[None])[0][0]] == "serial_singularity"
    sim, core, run = make(home=start)
    assert core.state == TRACKING and "retreat" in core.reason
    i0 = len(run.log.t)
    run.run_until_idle(20000)
    assert core.state == HOLD
    L = run.log.arrays()
    end = sim.platform_position()
    assert workspace_check(P, end[None])[0][0] == 0             # it ends at a usable point
    assert np.linalg.norm(end - start) < 0.05                   # close by, not a trip home
    e = np.linalg.norm(L["p"] - L["p_des"], axis=1)
    assert np.nanmax(e) < 0.1e-3                                # m: it starts where the arm is
    assert np.nanmax(np.abs(L["tau"])) < 10.0                   # N m: no slam (the attack saw 60)
    qd = np.diff(L["q"], axis=0) / sim.period
    assert np.abs(qd).max() < 10.0                              # rad/s (the attack saw 52)
    ok, msg = submit_goal(core, np.array(P.home), now=sim.t)     # and goals work again from there
    assert ok, msg


def test_a_reference_handed_over_after_its_start_never_starts_in_the_past():
    """Validation that outlasts start_lead (a starved I/O thread): from HOLD the line starts now
    from its first point (no jump into its middle); a late preemption is rejected."""
    t, p, v, a = paper_line("x", center=P.home).sample_uniform(1000)
    sim, core, run = make(home=p[0])
    ref = prepare_cartesian(core, t, p, v, a, start=sim.t, label="line")
    run.run(100)                                                   # 20 ms go by before the hand-over
    now = sim.t
    ok, msg = core.install(ref, now)
    assert ok and core.state == TRACKING and core.ref.t0 == now
    assert any("started 20.0 ms after its requested start" in e for e in core.events)
    assert np.linalg.norm(core.admission.desired_cartesian(core.snapshot(), now)[0] - p[0]) < 1e-9       # its first point, now
    run.run(200)                                                   # 40 ms into the line
    late = prepare_cartesian(core, t[40:] - t[40], p[40:], v[40:], a[40:], start=sim.t,
                                  label="the rest of the line")                 # continues the line
    run.run(10)
    ok, msg = core.install(late, sim.t)
    assert late.after_tracking
    assert not ok and "arrived 2.0 ms after its start time" in msg and core.state == TRACKING and core.ref is not late


def test_admission_reads_only_its_snapshot_and_the_tick_refuses_a_stale_one():
    """Admission is a function of (snapshot, target): a snapshot taken in HOLD validates the same
    whatever the loop does meanwhile, and the tick refuses the result once the state has moved on."""
    from delta_control.control.admission import Admission, ReferenceSnapshot
    t, p, v, a = paper_line("x", center=P.home).sample_uniform(1000)
    sim, core, run = make(home=p[0])
    snap = core.snapshot()
    assert isinstance(snap, ReferenceSnapshot) and snap.state == HOLD and snap.ref is None
    adm = Admission(ROBOT, core.cfg)
    first = adm.cartesian(snap, t, p, v, a, sim.t, "line")
    assert submit_cartesian(core, t, p, v, a, now=sim.t, label="running")[0] and core.state == TRACKING
    run.run(50)
    again = adm.cartesian(snap, t, p, v, a, sim.t, "line")        # the live state is TRACKING now
    assert not again.after_tracking and again.epoch == snap.epoch
    assert np.array_equal(first.q, again.q) and np.array_equal(first.peak_tau, again.peak_tau)
    ok, msg = core.install(again, sim.t + 0.5 * core.cfg.dt)
    assert not ok and "validated while HOLD but the controller is now TRACKING" in msg, msg
    assert core.ref.label == "running"


def test_new_gains_between_ticks_are_bumpless_beyond_what_the_gain_itself_means():
    """The integral is kept as the torque it contributes: a new I gain does not step the output,
    a new P gain steps it by exactly dP * e; a smaller i_clamp clamps the kept integral."""
    g = PidGains(3000.0, 60000.0, 20.0, 20.0, 60.0, 0.0)
    pid = JointPID((g,) * 3, 2e-4)
    q_ref, q = [0.0010, -0.0005, 0.0], [0.0, 0.0, 0.0]
    for _ in range(50):
        u0 = pid.update(q_ref, [0.0] * 3, q, [0.0] * 3)
    integ = list(pid.integ)
    pid.set_gains((PidGains(4000.0, 60000.0, 20.0, 20.0, 60.0, 0.0), PidGains(3000.0, 1.0, 20.0, 20.0, 60.0, 0.0),
                   PidGains(3000.0, 60000.0, 20.0, 0.001, 60.0, 0.0)))
    assert pid.integ[:2] == integ[:2] and abs(pid.integ[2]) <= 0.001
    u1 = pid.update(q_ref, [0.0] * 3, q, [0.0] * 3)
    step0 = u1[0] - u0[0] - (pid.integ[0] - integ[0])
    assert abs(step0 - 1000.0 * q_ref[0]) < 1e-9                         # dP * e, nothing else
    assert abs(u1[1] - u0[1] - (pid.integ[1] - integ[1])) < 1e-9          # new I: no step


# ------------------------------------------------------------------ execution constraints (JTC's names)
def _run_line(sim, core, run, tr, ticks=60000):
    t, p, v, a = tr.sample_uniform(1000)
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert ok, msg
    i0 = len(run.log.t)
    run.run_until_idle(ticks)
    run.run(int(0.6 / sim.period))                  # past goal_time
    return run.log.arrays(), i0


@pytest.mark.parametrize("name", ["line x", "line y", "pick-and-place x3"])
def test_the_demo_trajectories_pass_the_default_constraints_with_a_margin(name):
    """The shipped defaults: no abort on the demo's trajectories, the goal reached within
    goal_time, and the tracking errors at most a fifth of the path tolerances."""
    from delta_control.control.trajectory import pick_and_place
    tr = {"line x": paper_line("x", center=P.home), "line y": paper_line("y", center=P.home),
          "pick-and-place x3": pick_and_place(center=(0.0, 0.0, 0.40), cycles=3)}[name]
    sim, core, run = make(home=tr.sample(np.array([0.0]))[0][0])
    c = core.cfg
    L, i0 = _run_line(sim, core, run, tr)
    assert core.constraints.aborted == 0 and core.constraints.goals_reached == 1 and core.constraints.goals_missed == 0, core.reason
    assert core.state == HOLD and "goal reached" in core.reason
    late = float(core.reason.split("goal reached ")[1].split(" ms")[0]) * 1e-3
    assert late < c.goal_time / 5
    tracking = [i for i in range(i0, len(L["t"])) if L["state"][i] == TRACKING]
    e = np.linalg.norm(L["p"][tracking] - L["p_des"][tracking], axis=1)
    assert e.max() < c.cartesian_trajectory_tolerance / 5
    eq = np.abs(L["q"][tracking] - L["q_des"][tracking])
    assert (eq.max(axis=0) < np.array(c.joint_trajectory_tolerance) / 5).all()


def test_a_robot_that_cannot_follow_is_aborted_to_a_stop_on_its_path():
    """Drives too weak for the 7 m/s line (12 N m of the 35 it needs): the joint error passes
    constraints.<joint>.trajectory, the reference stops on the line instead of running on,
    and the controller holds there - no fault, no slam, the arm ends on the line."""
    tr = paper_line("x", center=P.home)
    start = tr.sample(np.array([0.0]))[0][0]
    sim, core, run = make(home=start, drive=DriveConfig(torque_limit=12.0))
    L, i0 = _run_line(sim, core, run, tr)
    assert core.constraints.aborted == 1 and core.state == HOLD, core.reason
    assert "stopped on the path after an abort" in core.reason and "constraints.joint_" in core.reason
    assert core.constraints.goals_reached == core.constraints.goals_missed == 0          # an aborted trajectory has no goal
    end = sim.platform_position()
    assert np.hypot(end[1] - start[1], end[2] - start[2]) < 1e-5              # m: on the line
    assert end[0] - start[0] < 0.1                                           # stopped early, not at its end
    qd = np.diff(L["q"][i0:], axis=0) / sim.period
    assert np.abs(qd).max() < 12.0          # rad/s; running on to the end it reached 21 (a 7 m/s line: 35)
    # with the constraints off (0) the supervision's following-error window stops it: a controlled stop, then FAULT
    sim, core, run = make(home=start, drive=DriveConfig(torque_limit=12.0), joint_trajectory_tolerance=(0.0,) * 3,
                          cartesian_trajectory_tolerance=0.0)
    _run_line(sim, core, run, tr)
    assert core.constraints.aborted == 0 and core.state == FAULT and "following error" in core.reason, core.reason
    assert "stopped in" in core.reason and sim.drives.state == "disabled"
    # and with the supervision off too, the same robot runs on to the end
    sim, core, run = make(home=start, drive=DriveConfig(torque_limit=12.0), joint_trajectory_tolerance=(0.0,) * 3,
                          cartesian_trajectory_tolerance=0.0, supervision=SupervisionLimits(following_error=(0.0,) * 3,
                                                                                            cartesian_following_error=0.0))
    _run_line(sim, core, run, tr)
    assert core.constraints.aborted == 0 and "trajectory finished" in core.reason


def test_the_cartesian_path_tolerance_aborts_to_a_smooth_stop():
    """constraints.cartesian.trajectory (m) is checked at dynamics_rate on Cartesian
    trajectories; the stop's reference has no step in position or velocity."""
    tr = paper_line("x", center=P.home)
    sim, core, run = make(home=tr.sample(np.array([0.0]))[0][0], cartesian_trajectory_tolerance=0.0002)
    L, i0 = _run_line(sim, core, run, tr)
    assert core.constraints.aborted == 1 and "constraints.cartesian.trajectory 0.2 mm" in core.reason, core.reason
    pdes = L["p_des"][i0:]
    vdes = np.diff(pdes, axis=0) / sim.period
    assert np.linalg.norm(vdes, axis=1).max() < 7.0 * 1.01                    # never faster than the line
    acc = np.linalg.norm(np.diff(vdes, axis=0), axis=1) / sim.period
    assert acc.max() < core.cfg.max_cartesian_acceleration * 1.05             # no velocity step
    assert np.linalg.norm(vdes[-100:], axis=1).max() < 1e-6                   # at rest


def test_a_goal_not_reached_within_goal_time_is_reported_and_the_robot_holds():
    tr = paper_line("x", center=P.home)
    sim, core, run = make(home=tr.sample(np.array([0.0]))[0][0], joint_goal_tolerance=(1e-9,) * 3, goal_time=0.05)
    _run_line(sim, core, run, tr)
    assert core.constraints.goals_missed == 1 and core.state == HOLD
    assert "goal not reached within constraints.goal_time 0.05 s" in core.reason
    assert "constraints.joint_" in core.reason and ".goal 1e-09 rad" in core.reason, core.reason


def test_a_trajectory_ending_in_motion_gets_a_validated_stop_when_allowed():
    """allow_nonzero_velocity_at_trajectory_end: true appends a jerk-limited stop (validated with
    the rest) instead of a velocity step at the end."""
    t = np.array([0.0, 0.1])
    p = np.array([P.home, np.array(P.home) + [0.05, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    sim, core, run = make(home=P.home, allow_nonzero_velocity_at_trajectory_end=True)
    ok, msg = submit_cartesian(core, t, p, v, now=sim.t)
    assert ok and "stop from 0.5 m/s at its end" in msg, msg
    i0 = len(run.log.t)
    run.run_until_idle(5000)
    run.run(3000)
    pdes = run.log.arrays()["p_des"][i0:]
    vdes = np.diff(pdes, axis=0) / sim.period
    assert np.abs(np.diff(vdes, axis=0)).max() < 0.02                         # m/s per tick: no step
    assert pdes[-1][0] > p[-1][0] and core.constraints.goals_reached == 1                 # it ran on, then stopped
    # the stop is validated like the rest: one that would leave the workspace is rejected
    sim, core, run = make(home=P.home, allow_nonzero_velocity_at_trajectory_end=True)
    down = np.array([P.home, np.array(P.home) + [0.0, 0.0, 0.1]])
    ok, msg = submit_cartesian(core, np.array([0.0, 0.1]), down, np.array([[0, 0, 0], [0, 0, 3.0]]), now=sim.t)
    assert not ok and "not usable" in msg, msg                 # 3 m/s down at z = 0.42 m: the stop overruns
    ok, msg = submit_cartesian(core, np.array([0.0, 0.1]), down, now=sim.t)
    assert ok, msg                                             # the same points, ending at rest
