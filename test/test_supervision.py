"""What the controller watches in every commanding state and how it stops (lockstep, no ROS):
following error, joint speed and command age are each a FAULT after a controlled stop; a stop
request while tracking stops on the path; a starved loop cannot throw the arm."""
import numpy as np

from delta_control.closed_loop.lockstep import submit_cartesian
from delta_control.control.controller_config import ControllerConfig
from delta_control.control.core import ControllerCore
from delta_control.shared.states import FAULT, HOLD, IDLE, STOPPING, TRACKING
from delta_control.control.supervision import REST_SPEED, SupervisionLimits, ramp_to_rest
from delta_control.control.trajectory import paper_line
from delta_control.model.robot import DeltaRobot
from delta_control.closed_loop.lockstep import LockstepRunner
from delta_control.sim.servo_sim import DeltaSim, DriveConfig

ROBOT = DeltaRobot()
P = ROBOT.params
LINE = paper_line("x", center=P.home)
START = LINE.sample(np.array([0.0]))[0][0]


def make(home=START, drive=DriveConfig(), **cfg):
    sim = DeltaSim(P, "full", drive, home=home)
    core = ControllerCore(ROBOT, ControllerConfig(**cfg))
    run = LockstepRunner(sim, core)
    assert run.enable()[0]
    run.run(50)
    assert core.state == HOLD
    return sim, core, run


def start_line(sim, core):
    t, p, v, a = LINE.sample_uniform(1000)
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert ok, msg


def run_until(run, cond, n=20000):
    for _ in range(n):
        run.run(1)
        if cond():
            return
    raise AssertionError("condition never met")


def speeds(sim, run, i0):
    q = np.array(run.log.q[i0:])
    return np.abs(np.diff(q, axis=0)).max(axis=1) / sim.period


def test_ramp_to_rest_starts_at_the_measured_state_and_decelerates_at_the_given_rate():
    q, qd, qdd = ramp_to_rest([0.1, 0.2, 0.3], [10.0, -5.0, 0.0], [1000.0, 1000.0, 1000.0], 5000)
    assert np.allclose(q[0], [0.1, 0.2, 0.3]) and np.allclose(qd[0], [10.0, -5.0, 0.0])
    assert np.allclose(qd[-1], 0.0) and np.allclose(q[-1], q[-2])
    dv = np.diff(qd, axis=0) * 5000
    assert np.abs(dv).max() <= 1000.0 * (1 + 1e-9)
    # position is the integral of the speed (trapezoid), to the oracle v^2 / 2a
    assert np.allclose(q[-1] - q[0], [10.0 ** 2 / 2000, -5.0 ** 2 / 2000, 0.0], atol=2e-5)


def test_a_holding_arm_pushed_out_of_its_following_error_window_stops_under_control_then_faults():
    sim, core, run = make()
    i0 = len(run.log.t)
    j = sim.mj.arm_v[0]
    sim.data.qfrc_applied[j] = 120.0                 # a collision: 120 N m on joint 1, twice the drive
    run_until(run, lambda: core.state == STOPPING)
    assert "following_error" in core.reason and "(FAULT)" in core.reason
    sim.data.qfrc_applied[j] = 0.0                   # the obstacle is gone: the stop can hold the arm
    run_until(run, lambda: core.state != STOPPING)
    assert core.state == FAULT and "stopped in" in core.reason, core.reason
    assert sim.drives.state == "disabled" and sim.drives.brake_engaged
    assert speeds(sim, run, i0)[-1] < 5 * REST_SPEED
    # never a silent HOLD: there was no HOLD after the push
    assert HOLD not in run.log.state[len(run.log.state) - 100:]


def test_a_starved_loop_faults_with_a_controlled_stop_before_the_drives_time_out():
    """The controller's loop held for 4.4 ms (22 periods) while the drives run on its last
    torque: the command age is past supervision.max_command_age (set to 4 ms) but within the
    drives' 5 ms: the controller stops the arm under control, then FAULT."""
    sim, core, run = make(supervision=SupervisionLimits(max_command_age=0.004))
    start_line(sim, core)
    run.run(300)                                     # well into the line, torques at their peak
    assert core.state == TRACKING
    for _ in range(22):
        sim.step()                                   # the loop is starved: no tick, the drives hold
    run.run(1)
    assert core.state == STOPPING and "commands starved" in core.reason, core.reason
    assert sim.drives.state == "enabled"             # the drives did not have to step in
    run_until(run, lambda: core.state != STOPPING)
    assert core.state == FAULT and "stopped in" in core.reason


def test_a_long_stall_is_caught_by_the_drives_quick_stop_and_the_arm_keeps_off_its_stops():
    """The loop held 100 ms at the line's peak torque: the drives time out after 5 ms and stop
    the arm themselves; the controller then reports the drives' FAULT, never HOLD or TRACKING.
    (Before, the drives held the torque for their 250 ms and the arm reached its joint stops.)"""
    sim, core, run = make()
    start_line(sim, core)
    run.run(300)
    qs = []
    for _ in range(500):
        sim.step()
        qs.append(sim.joint_state_true()[0].copy())
    assert sim.drives.state == "fault" and "command timeout" in sim.drives.fault_reason
    assert not sim.drives.stopping and sim.drives.brake_engaged
    qs = np.array(qs)
    margin = min((qs - P.theta_min).min(), (P.theta_max - qs).max() if False else (P.theta_max - qs).min())
    assert margin > 0.2                              # rad from either joint stop
    run.run(1)
    assert core.state == FAULT and "drives fault" in core.reason


def test_a_joint_faster_than_the_speed_limit_stops_under_control():
    sim, core, run = make(supervision=SupervisionLimits(max_joint_speed=8.0))
    start_line(sim, core)
    i0 = len(run.log.t)
    run_until(run, lambda: core.state == STOPPING)
    assert "supervision.max_joint_speed 8" in core.reason
    run_until(run, lambda: core.state != STOPPING)
    assert core.state == FAULT and "stopped in" in core.reason
    v = speeds(sim, run, i0)
    assert v.max() < 8.0 * 1.5                      # the stop took it from ~8 rad/s to rest
    dv = np.abs(np.diff(v)) / sim.period
    assert np.percentile(dv, 99) < 0.5 * P.max_acceleration * 1.6


def test_a_stop_request_while_tracking_stops_on_the_path_then_the_drives_off_then_idle():
    sim, core, run = make()
    start_line(sim, core)
    run.run(200)
    fb = sim.feedback()
    ok, msg = core.request_stop(sim.t, fb.position, fb.velocity, "deactivate requested")
    assert ok and core.state == STOPPING and "controlled stop" in msg
    i0 = len(run.log.t)
    run_until(run, lambda: core.state != STOPPING)
    assert core.state == IDLE and "deactivate requested" in core.reason and "stopped in" in core.reason
    assert sim.drives.state == "disabled" and sim.drives.brake_engaged
    p = np.array(run.log.p[i0:])
    assert np.abs(p[:, 1:] - START[1:]).max() < 5e-4          # m: on the x line all the way
    assert p[-1, 0] - START[0] < LINE.sample(np.array([LINE.duration]))[0][0][0] - START[0]   # before its end
    for _ in range(500):                                      # then the brakes hold it
        sim.step()
    assert np.linalg.norm(sim.platform_position() - p[-1]) < 1e-3


def test_a_stop_request_in_hold_turns_the_drives_off_at_once_and_targets_are_refused_meanwhile():
    sim, core, run = make()
    fb = sim.feedback()
    core.request_stop(sim.t, fb.position, fb.velocity, "exit requested")
    t, p, v, a = LINE.sample_uniform(1000)
    ok, msg = submit_cartesian(core, t, p, v, a, now=sim.t)
    assert not ok and "STOPPING" in msg
    run_until(run, lambda: core.state != STOPPING, 2000)
    assert core.state == IDLE and sim.drives.state == "disabled"
    assert len(run.log.t) < 50 + 1 + 2000
