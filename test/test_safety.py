"""Attacks on the running nodes, as a careless operator, a crashing process and a stray node
would make them (issue "Safety first").  Lockstep wherever timing could fake or hide a result;
realtime only where the attack needs wall time (a stalled process), with assertions on states
and distances, never on durations."""
import math
import signal
import subprocess
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import MultiDOFJointTrajectory

from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg
from delta_control.ros.plumbing.qos import LATCHED
from delta_control.control.trajectory import paper_line, pick_and_place

SERVO_DIAG = "delta_control: servo drives"
CONTROLLER_DIAG = "delta_control: controller"


LINKS = ["topics", "in_process"]       # two processes over DDS | one process (bringup)


def bring_up(rig, mode="lockstep", servo=None, link="topics", **ctrl):
    servo = dict(mode=mode, diagnostics_rate=10.0, autostart=True, **(servo or {}))
    if link == "in_process":
        rig.start_bringup(servo=servo, controller=dict(loop_mode=mode, **ctrl))
    else:
        rig.start("servo", "servo.node", ["servo.yaml"], **servo)
        rig.start("controller", "controller.node", ["controller.yaml"], loop_mode=mode, **ctrl)
    assert rig.transition("controller", "configure")
    pub = rig.publisher(MultiDOFJointTrajectory, "/controller/cartesian_trajectory")
    rig.wait(lambda: pub.get_subscription_count() > 0, 20, "the controller")
    assert rig.transition("controller", "activate"), rig.status[-3:]     # (it waits for fresh feedback itself)
    rig.wait_status("HOLD", 10)
    return pub


def watch(rig):
    """Joint speeds, tracking errors, true platform points and drive states as they arrive."""
    w = {"v": [], "err": [], "p": [], "drive": [], "v_at": [], "err_at": []}     # *_at: (sim time, value)

    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    def on_state(m):
        if len(m.name) == 3:
            w["v"].append(np.abs(m.velocity).max())
            w["v_at"].append((stamp(m), w["v"][-1]))

    def on_error(m):
        w["err"].append(math.hypot(m.vector.x, m.vector.y, m.vector.z))
        w["err_at"].append((stamp(m), w["err"][-1]))
    rig.node.create_subscription(JointState, "/joint_states", on_state, 1000)
    rig.node.create_subscription(Vector3Stamped, "/controller/tracking_error", on_error, 1000)
    rig.node.create_subscription(PointStamped, "/delta/servo/platform_position",
                                 lambda m: w["p"].append((m.point.x, m.point.y, m.point.z)), 1000)
    rig.node.create_subscription(DiagnosticStatus, "/delta/servo/drive_state",
                                 lambda m: w["drive"].append({kv.key: kv.value for kv in m.values}), LATCHED)
    return w


def sim_time(rig):
    box = []
    sub = rig.node.create_subscription(JointState, "/delta/servo/joint_feedback", lambda m: box.append(m.header.stamp), 10)
    rig.wait(lambda: box, 10, "joint feedback")
    rig.node.destroy_subscription(sub)
    return box[-1].sec + box[-1].nanosec * 1e-9


# ------------------------------------------------------------------ 1. one truth about the drives
@pytest.mark.parametrize("link", LINKS)
def test_drives_disabled_behind_the_controllers_back_fault_it_and_reactivating_does_not_jump(rig, link):
    """Lockstep; the trajectory lasts 3.7 s of sim time and the servo's service is matched before
    it starts, so that the disable lands while TRACKING however slow the host is."""
    pub = bring_up(rig, link=link)
    w = watch(rig)
    rig.client(SetBool, "/delta/servo/enable")
    t, p, v, a = pick_and_place(center=(0.0, 0.0, 0.40), cycles=8).sample_uniform(500)   # <= max_points
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait_status("TRACKING", 10, n0)
    rig.observe(0.3, "the trajectory under way before the operator's call")
    r = rig.call(SetBool, "/delta/servo/enable", SetBool.Request(data=False))      # the operator's call
    assert r.success
    s = rig.wait_status("FAULT", 10, n0)
    assert "drives disabled" in s and "TRACKING" in s, s
    assert not any(x.startswith("HOLD: trajectory finished") for x in rig.status[n0:])
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the FAULT to deactivate the controller")
    n1 = len(rig.status)
    assert rig.transition("controller", "activate"), rig.status[-3:]          # the reset: explicit
    rig.wait_status("HOLD: fault reset", 10, n1)
    rig.wait(lambda: w["drive"][-1]["state"] == "enabled", 10, "the drives' report of their enabling")
    t_on = float(w["drive"][-1]["sim_time_s"])   # states stamped before it are the quick stop's, still queued

    def after(key):
        return [x for t, x in w[key] if t >= t_on]
    rig.wait(lambda: len(after("v_at")) > 100 and len(after("err_at")) > 100, 60, "a hundred states after the reset")
    assert max(after("v_at")) < 0.5            # rad/s: the arm stays where it stopped (was 52 rad/s)
    assert max(after("err_at")) < 0.1e-3       # m: the hold point is the measured position


def test_a_drive_fault_is_never_reported_as_hold(rig):
    """Realtime: the controller is stopped until the drives' watchdog trips (250 ms of sim time:
    about 0.5 s of wall time on a 2-core host, more when it is loaded, so the stop is not a fixed
    wall time); when it runs again it must report FAULT naming the drives, not HOLD."""
    bring_up(rig, mode="realtime")
    ctrl = rig.procs[1]
    n0 = len(rig.status)
    ctrl.p.send_signal(signal.SIGSTOP)
    try:
        rig.wait(lambda: rig.diag.get(SERVO_DIAG, {}).get("state") == "fault", 20, "drive fault")
    finally:
        ctrl.p.send_signal(signal.SIGCONT)
    rig.wait(lambda: any(x.startswith("FAULT") and ("drives fault" in x or "stale feedback" in x)
                         for x in rig.status[n0:]), 10, "the controller's FAULT naming the drives")
    rig.observe(1.0, "the FAULT staying latched")
    assert rig.status[-1].startswith("FAULT"), rig.status[-3:]
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the FAULT to leave active")
    assert rig.status[-1].startswith("FAULT")                                  # the latch stays


def test_a_controller_stalled_mid_line_recovers_with_one_activate(rig):
    """Realtime: the controller is stopped while it tracks a line until the drives' command
    watchdog faults them (their owner's commands stopped).  When it runs again it reports FAULT
    and leaves active; one activate is the reset: the drives it owned reset, then enabled,
    HOLD at the measured position (no restart of either process)."""
    pub = bring_up(rig, mode="realtime")
    ctrl = rig.procs[1]
    t, p, v, a = paper_line("x").sample_uniform(1000)
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait_status("TRACKING", 10, n0)
    ctrl.p.send_signal(signal.SIGSTOP)
    try:
        rig.wait(lambda: rig.diag.get(SERVO_DIAG, {}).get("state") == "fault", 20, "drive fault")
    finally:
        ctrl.p.send_signal(signal.SIGCONT)
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 20, "the FAULT to leave active")
    assert any(x.startswith("FAULT") for x in rig.status[n0:]), rig.status[n0:]
    n1 = len(rig.status)
    assert rig.transition("controller", "activate"), rig.status[n1:]
    rig.wait_status("HOLD: fault reset", 10, n1)
    rig.wait(lambda: rig.diag.get(SERVO_DIAG, {}).get("state") == "enabled", 10, "the drives enabled again")


@pytest.mark.parametrize("link", LINKS)
def test_the_servo_deactivated_under_a_holding_controller_faults_it_and_refuses_to_enable(rig, link):
    """Deactivating the hardware's node (drives off, brakes) is a FAULT for its controller, which
    leaves active; activating the controller again is refused while the drives' node is inactive."""
    bring_up(rig, link=link)
    n0 = len(rig.status)
    assert rig.transition("mujoco_servo", "deactivate")
    s = rig.wait_status("FAULT", 10, n0)
    assert "drives disabled" in s, s
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the controller to leave active")
    n1 = len(rig.status)
    assert not rig.transition("controller", "activate")
    s = rig.wait_status("FAULT: activate refused", 10, n1)         # the drives refused: the FAULT stays latched
    assert "mujoco_servo is not active" in s, s
    assert rig.lifecycle_state("controller") == "inactive"
    assert rig.transition("mujoco_servo", "activate") and rig.transition("controller", "activate")
    rig.wait_status("HOLD: fault reset", 10, n1)                   # activate was the reset


def test_enable_waits_for_the_drives_report_and_refuses_without_one(rig):
    """A feedback source without a drive state (a restarted controller before the latched state
    has arrived, or a foreign feedback publisher): enabling is refused, the drives never asked."""
    rig.start("controller", "controller.node", ["controller.yaml"], loop_mode="lockstep")
    assert rig.transition("controller", "configure")
    fb = rig.publisher(JointState, "/delta/servo/joint_feedback")

    def feed():
        m = JointState(name=["joint_1", "joint_2", "joint_3"], position=[0.3] * 3, velocity=[0.0] * 3,
                       effort=[0.0] * 3)
        fb.publish(m)
    rig.node.create_timer(0.01, feed)
    rig.wait(lambda: fb.get_subscription_count() > 0, 20, "the controller")
    assert not rig.transition("controller", "activate")
    s = rig.wait_status("IDLE: activate refused", 10)
    assert "have not reported their state" in s, s
    rig.observe(0.3, "no motion after the refusal")
    assert not any(x.startswith(("HOLD", "TRACKING", "STARTING")) for x in rig.status), rig.status


# ------------------------------------------------------------------ 2. no jumps: stale targets never run
def test_a_target_queued_before_a_disable_never_runs_after_the_next_enable(rig):
    pub = bring_up(rig)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    msg = cartesian_trajectory_msg(t, p, v, a)
    t_sim = sim_time(rig)
    s = int((t_sim + 1.0) * 1e9)
    msg.header.stamp.sec, msg.header.stamp.nanosec = s // 10 ** 9, s % 10 ** 9      # starts in 1 s (sim)
    n0 = len(rig.status)
    pub.publish(msg)
    rig.observe(0.5, "the waiting target is not rejected")
    assert not any("rejected" in x for x in rig.status[n0:]), rig.status[n0:]
    assert rig.transition("controller", "deactivate")
    assert rig.transition("controller", "activate"), rig.status[-3:]
    n1 = len(rig.status)
    rig.wait(lambda: sim_time(rig) > t_sim + 2.0, 120, "sim time past the stale start")
    rig.observe(0.3, "the stale target never starting")
    assert not any(x.startswith("TRACKING") for x in rig.status[n1:]), rig.status[n1:]


# ------------------------------------------------------------------ 3. only the owner commands
@pytest.mark.parametrize("link", LINKS)
def test_a_stray_publisher_cannot_move_the_arm_and_is_named(rig, link):
    bring_up(rig, link=link)
    w = watch(rig)
    stray = rig.publisher(Float64MultiArray, "/delta/servo/effort_command")
    rig.wait(lambda: stray.get_subscription_count() > 0, 10, "the servo")
    rig.wait(lambda: w["p"], 10, "the platform's position")
    p0 = np.array(w["p"][-1])
    for _ in range(300):
        stray.publish(Float64MultiArray(data=[-60.0, 60.0, -60.0]))
        rig.ex.spin_once(timeout_sec=0.002)
    rig.observe(1.2, "the platform staying where it is after the stray's commands")
    moved = np.abs(np.array(w["p"][-500:]) - p0).max()
    assert moved < 0.05e-3, f"the stray moved the platform {1e3 * moved:.2f} mm"     # the attack: 389 mm
    d = rig.diag[SERVO_DIAG]
    assert int(d["foreign_commands_rejected"]) > 0 and "/test_client" in d["foreign_publishers"], d
    assert rig.status[-1].startswith("HOLD")


def test_a_stray_publisher_does_not_feed_the_watchdog_of_a_dead_controller(rig):
    bring_up(rig, mode="realtime")
    stray = rig.publisher(Float64MultiArray, "/delta/servo/effort_command")
    rig.wait(lambda: stray.get_subscription_count() > 0, 10, "the servo")
    rig.procs[1].kill()
    for _ in range(500):
        stray.publish(Float64MultiArray(data=[1.0, 1.0, 1.0]))
        rig.ex.spin_once(timeout_sec=0.002)
    rig.wait(lambda: rig.diag.get(SERVO_DIAG, {}).get("state") == "fault", 10, "drive fault despite the stray")
    assert "command timeout" in rig.diag[SERVO_DIAG]["fault_reason"]
    assert rig.diag[SERVO_DIAG]["brake_engaged"] == "True"


def _fake_servo(rig):
    """A stray node's feedback publisher and a drive state naming it as the servo's feedback."""
    from diagnostic_msgs.msg import KeyValue
    from delta_control.ros.plumbing.qos import HOT_PUB, LATCHED_PUB
    from delta_control.ros.plumbing.ffi import publisher_gid
    fb = rig.node.create_publisher(JointState, "/delta/servo/joint_feedback", HOT_PUB)
    ds = rig.node.create_publisher(DiagnosticStatus, "/delta/servo/drive_state", LATCHED_PUB)
    lie = DiagnosticStatus(values=[KeyValue(key=k, value=v) for k, v in (
        ("state", "enabled"), ("brake_engaged", "False"), ("feedback_gid", publisher_gid(fb).hex()))])
    return fb, ds, lie


def test_a_stray_servo_cannot_take_the_loop_over(rig):
    """A stray node publishes a drive state naming its own feedback publisher, then fake joint
    feedback 0.3 rad off: the controller stays bound to the servo it activated, stops under
    control on that servo's feedback and reports the conflict (before: the platform moved 363 mm,
    HOLD)."""
    bring_up(rig)
    w = watch(rig)
    fb, ds, lie = _fake_servo(rig)
    rig.wait(lambda: fb.get_subscription_count() > 0, 10, "the controller's feedback reader")
    rig.wait(lambda: len(w["p"]) > 0, 30, "the true platform position")
    p0 = np.array(w["p"][-1])
    n0 = len(rig.status)
    ds.publish(lie)
    fake = JointState(name=["joint_1", "joint_2", "joint_3"], position=[0.6, 0.6, 0.6], velocity=[0.0] * 3,
                      effort=[0.0] * 3)
    for _ in range(500):
        fb.publish(fake)
        rig.ex.spin_once(timeout_sec=0.002)
    s = rig.wait_status("FAULT", 20, n0)
    assert "source conflict" in s and "stopped in" in s, s
    assert any(x.startswith("STOPPING: source conflict") for x in rig.status[n0:]), rig.status[n0:]
    rig.observe(0.5, "the platform at rest after the stop")
    moved = np.abs(np.array(w["p"]) - p0).max()
    assert moved < 1e-3, f"the stray moved the platform {1e3 * moved:.2f} mm"
    assert w["drive"][-1]["state"] == "disabled" and w["drive"][-1]["brake_engaged"] == "True"


def test_activate_refuses_while_a_second_feedback_publisher_is_there(rig):
    rig.start("servo", "servo.node", ["servo.yaml"], mode="lockstep", autostart=True)
    rig.start("controller", "controller.node", ["controller.yaml"], loop_mode="lockstep")
    assert rig.transition("controller", "configure")
    fb, _ds, _lie = _fake_servo(rig)
    rig.wait(lambda: fb.get_subscription_count() > 0, 20, "the controller")
    fake = JointState(name=["joint_1", "joint_2", "joint_3"], position=[0.6] * 3, velocity=[0.0] * 3, effort=[0.0] * 3)
    timer = rig.node.create_timer(0.01, lambda: fb.publish(fake))     # a second source, publishing
    rig.wait(lambda: len({bytes(i.endpoint_gid) for i in rig.node.get_publishers_info_by_topic(
        "/delta/servo/joint_feedback")}) >= 2, 10, "two feedback publishers")
    rig.observe(0.6, "the controller hearing both (its window is 0.5 s)")
    n0 = len(rig.status)
    assert not rig.transition("controller", "activate")
    s = rig.wait_status("IDLE: activate refused", 10, n0)
    assert "joint feedback from 2 publishers" in s and "binds to one servo only" in s, s
    rig.node.destroy_timer(timer)
    rig.observe(0.6, "the second source silent for the controller's 0.5 s window")
    assert rig.transition("controller", "activate"), rig.status[-3:]


@pytest.mark.parametrize("link,why", [("topics", "does not come from the process"),
                                      ("in_process", "activate /controller")])
def test_only_the_commanding_controller_may_enable_or_reset_the_drives(rig, link, why):
    """Two processes: rmw's request header names the client, and a node in another process is
    refused.  One process: the controller beside the drives uses no service, so enable and reset
    over DDS are refused whoever asks.  A stop (enable false) is anyone's, and a FAULT for it."""
    from std_srvs.srv import Trigger
    bring_up(rig, link=link)
    r = rig.call(SetBool, "/delta/servo/enable", SetBool.Request(data=True))
    assert not r.success and why in r.message, r.message
    r = rig.call(Trigger, "/delta/servo/reset", Trigger.Request())
    assert not r.success and why in r.message, r.message
    rig.wait_new_diagnostics(SERVO_DIAG)
    assert rig.status[-1].startswith("HOLD")
    assert int(rig.diag[SERVO_DIAG]["refused_requests"]) == 2
    n0 = len(rig.status)
    assert rig.call(SetBool, "/delta/servo/enable", SetBool.Request(data=False)).success
    s = rig.wait_status("FAULT", 10, n0)
    assert "drives disabled" in s, s


def test_a_refused_activate_leaves_the_fault_latched(rig):
    """Activate is the reset, but only when it can enable: without a servo it is refused and the
    FAULT stays as it was (before: 'IDLE: fault cleared', although nothing was reset)."""
    bring_up(rig, lockstep_feedback_timeout=0.5)
    rig.procs[0].kill()
    s = rig.wait_status("FAULT", 20)
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the FAULT to deactivate the controller")
    n0 = len(rig.status)
    assert not rig.transition("controller", "activate")
    r = rig.wait_status("FAULT: activate refused", 30, n0)
    assert "the FAULT stays latched" in r, r
    rig.observe(0.5, "the FAULT staying latched after the refused activate")
    assert not any(x.startswith("IDLE") for x in rig.status[n0:]), rig.status[n0:]
    assert rig.status[-1].startswith("FAULT")


def test_a_start_stamped_in_the_future_is_announced_not_silent(rig):
    pub = bring_up(rig)
    now = sim_time(rig)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    msg = cartesian_trajectory_msg(t, p, v, a)
    ns = int((now + 3.0) * 1e9)
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10 ** 9, ns % 10 ** 9
    n0 = len(rig.status)
    pub.publish(msg)
    s = rig.wait_status("HOLD: cartesian trajectory accepted: starts at", 10, n0)
    assert "(its header.stamp)" in s and ("in 2.9" in s or "in 3.0" in s), s


def test_a_second_controller_refuses_to_start(rig):
    bring_up(rig)
    second = rig.start("controller_b", "controller.node", ["controller.yaml"], loop_mode="lockstep")
    rig.wait(lambda: not second.alive(), 20, "the second controller to exit")
    assert second.p.returncode == 1
    assert "another node named /controller" in second.log()
    rig.observe(0.5, "the first controller holding on")
    assert rig.status[-1].startswith("HOLD") and rig.procs[1].alive()


# ------------------------------------------------------------------ 4. stopping is an action
def test_ctrl_c_on_the_controller_turns_the_drives_off(rig):
    bring_up(rig)
    w = watch(rig)
    rig.wait(lambda: w["drive"] and w["drive"][-1]["state"] == "enabled", 10, "the drives' state: enabled")
    rig.procs[1].stop(signal.SIGINT, timeout=15)
    rig.wait(lambda: w["drive"][-1]["state"] == "disabled", 10, "drives off after Ctrl-C")
    assert w["drive"][-1]["brake_engaged"] == "True"
    assert "exit: drives off" in rig.procs[1].log()


def test_a_controller_fault_commands_the_drives_off(rig):
    bring_up(rig, lockstep_feedback_timeout=0.5)
    w = watch(rig)
    servo = rig.procs[0]
    n0 = len(rig.status)
    servo.p.send_signal(signal.SIGSTOP)                      # no answers: the controller faults
    try:
        rig.wait_status("FAULT", 10, n0)
    finally:
        servo.p.send_signal(signal.SIGCONT)                  # the servo then takes the disable request
    rig.wait(lambda: w["drive"] and w["drive"][-1]["state"] == "disabled", 10, "drives off after FAULT")
    assert w["drive"][-1]["brake_engaged"] == "True"


def test_pacing_never_disables_the_drives_watchdog(rig):
    bring_up(rig, mode="realtime", servo={"pace_to_commands": 1})
    rig.procs[1].kill()
    rig.wait(lambda: rig.diag.get(SERVO_DIAG, {}).get("state") == "fault", 10, "drive fault while paced")
    assert "command timeout" in rig.diag[SERVO_DIAG]["fault_reason"]
    # the fault reaction: a quick stop, then the brakes
    rig.wait(lambda: rig.diag[SERVO_DIAG]["brake_engaged"] == "True", 10, "the brakes after the quick stop")


# ------------------------------------------------------------------ 5. targets checked for what comes after them
def test_stamps_names_and_sizes_are_checked_before_anything_moves(rig):
    pub = bring_up(rig, max_points=500)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    far = cartesian_trajectory_msg(t, p, v, a)
    far.header.stamp.sec = int(time.time())                  # a wall-clock stamp on a sim-time controller
    cases = [(far, "max_start_delay"),
             (cartesian_trajectory_msg(t, p, v, a, joint="gripper"), "joint_names"),
             (cartesian_trajectory_msg(np.arange(5000) * 1e-3, np.tile(P_HOME, (5000, 1))), "max_points")]
    rig.expect_rejections(pub, cases)
    rig.observe(0.5, "none of them starting")
    assert not any(x.startswith("TRACKING") for x in rig.status)


P_HOME = (0.0, 0.0, 0.32)


# ------------------------------------------------------------------ 7. bad input ends cleanly
def _run_node(module, *args):
    from delta_control.tools.launch import node_cmd, ros_env
    return subprocess.run(node_cmd(module) + list(args), env=ros_env(198), capture_output=True, text=True, timeout=60)


def test_a_parameter_typo_exits_2_naming_the_closest_key(tmp_path):
    f = tmp_path / "typo.yaml"
    f.write_text("/**:\n  ros__parameters:\n    robot:\n      paylaod: 1.0\n")
    r = _run_node("controller.node", "--params-file", str(f))
    assert r.returncode == 2, r.stderr
    assert "robot.paylaod" in r.stderr and "robot.payload" in r.stderr and "Traceback" not in r.stderr + r.stdout
    f.write_text("controller:\n  ros__parameters:\n    gains:\n      joint_1: {pp: 1.0}\n")
    r = _run_node("controller.node", "--params-file", str(f))
    assert r.returncode == 2 and "gains.joint_1.pp" in r.stderr and "gains.joint_1.p" in r.stderr, r.stderr


def test_a_missing_or_malformed_parameter_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller: [unclosed\n")
    for module in ("controller.node", "servo.node"):
        for path in ("/nonexistent.yaml", str(bad)):
            r = _run_node(module, "--params-file", path)
            assert r.returncode == 2, (module, path, r.stderr)
            assert path in r.stderr and "Traceback" not in r.stderr + r.stdout, r.stderr


# ------------------------------------------------------------------ the feedback-driven loop and the one clock
def test_every_fresh_feedback_gets_exactly_one_command_and_every_stamp_is_sim_time(rig):
    """Lockstep: the servo steps once per command, the controller answers each new state once
    (counted by the nodes themselves, in /diagnostics); /joint_states carries the stamps of the
    feedback it answered, /clock the same sim time."""
    from rosgraph_msgs.msg import Clock
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    bring_up(rig, diagnostics_rate=10.0, state_publish_rate=1000)     # joint_states every 5th period
    rel = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    fb, js, clock = [], [], []
    rig.node.create_subscription(JointState, "/delta/servo/joint_feedback",
                                 lambda m: fb.append(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec), rel)
    rig.node.create_subscription(JointState, "/joint_states",   # (the actuated joints' messages)
                                 lambda m: len(m.name) == 3 and js.append(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec),
                                 rel)
    rig.node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec * 10 ** 9 + m.clock.nanosec), rel)
    rig.wait(lambda: SERVO_DIAG in rig.diag and "delta_control: controller" in rig.diag, 10, "both nodes' diagnostics")

    def counts():
        s, c = rig.diag[SERVO_DIAG], rig.diag["delta_control: controller"]
        return (round(float(s["sim_time_s"]) / 2e-4), int(s["commands_accepted"]), int(c["commands_published"]),
                int(c["commands_resent"]), int(s["stale_commands_dropped"]))
    steps0, acc0, pub0, res0, stale0 = counts()
    w0 = time.monotonic()
    rig.wait(lambda: counts()[0] - steps0 > 300, 20, "300 lockstep periods")
    rig.wait_new_diagnostics(SERVO_DIAG)
    rig.wait_new_diagnostics("delta_control: controller")
    steps1, acc1, pub1, res1, stale1 = counts()
    step_rate = (steps1 - steps0) / (time.monotonic() - w0)     # lockstep periods per wall second
    assert steps1 - steps0 > 300
    assert abs((steps1 - steps0) - (acc1 - acc0)) <= 1               # one step per accepted command
    # a host stall > lockstep.republish_period makes the servo repeat its state and the controller
    # answer it again: only such repeated answers may be dropped as stale (none without a stall)
    resent = res1 - res0
    assert stale1 - stale0 <= resent + 1, (stale1 - stale0, resent)
    # the two nodes' diagnostics (10 Hz each) are gathered up to 0.1 s apart: at each of the two
    # reads the counts may differ by what the lockstep ran in that 0.1 s
    skew = 2 * 0.1 * step_rate + 5
    assert abs((pub1 - pub0 - resent) - (steps1 - steps0)) <= skew, (pub1 - pub0, resent, steps1 - steps0, skew)
    lo, hi = min(fb), max(fb)
    inside = [t for t in js if lo <= t <= hi]
    assert len(inside) > 50 and set(inside) <= set(fb)              # stamped with the feedback's sim time
    assert clock and min(clock) >= lo - 10 ** 9                        # /clock: the same clock


# ------------------------------------------------------------------ the servo in the controller's process
def test_in_process_every_period_is_answered_and_recorded(rig):
    """bringup, lockstep: /delta/servo/samples holds every servo period once, each answered by a
    finite command while the controller holds; /joint_states carries the stamps of those periods."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    bring_up(rig, link="in_process", state_publish_rate=1000)          # joint_states every 5th period
    rel = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    rows, js = [], []
    rig.node.create_subscription(Float64MultiArray, "/delta/servo/samples",
                                 lambda m: rows.append(np.asarray(m.data).reshape(m.layout.dim[0].size,
                                                                                  m.layout.dim[1].size)), rel)
    rig.node.create_subscription(JointState, "/joint_states",   # (the actuated joints' messages)
                                 lambda m: len(m.name) == 3 and js.append(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec),
                                 rel)
    rig.wait(lambda: len(rows) > 300, 60, "300 samples messages")
    a = np.vstack(rows)
    steps = np.round(a[:, 0] / 2e-4).astype(np.int64)
    assert np.all(np.diff(steps) == 1), "a period missing or repeated"
    assert np.isfinite(a[:, 10:13]).all() and np.abs(a[:, 10:13]).max() < 60.0      # every period answered
    assert np.abs(a[:, 1:4] - a[0, 1:4]).max() < 1e-3                                # and the arm holds
    ns = set((steps * 200_000).tolist())
    inside = [t for t in js if min(ns) <= t <= max(ns)]
    assert len(inside) > 50 and set(inside) <= ns                                    # one clock
    d = rig.diag[SERVO_DIAG]
    assert d["in_process"] == "True" and float(d["fresh_periods_pct"]) == 100.0, d


def test_in_process_realtime_every_state_message_carries_the_period_recorded_at_its_stamp(rig):
    """bringup, realtime: the periods run as steady runs, the ones where topics go out included
    (their messages made from the state the run leaves).  Each of /joint_states, ~/reference,
    joint_feedback and ~/platform goes out on every period of its rate through the line and the
    hold after it, and each message is the samples row of the period at its stamp: q, v and the
    command; the reference and the feedforward; the drives' report; FK of q.  The true platform is
    within 0.02 mm of FK of q (a period late: 1.4 mm at 7 m/s)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    pub = bring_up(rig, mode="realtime", link="in_process")
    rel = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    rows, got = {}, {k: [] for k in ("js", "ref", "fb", "plat", "true")}

    def step(stamp):
        return round((stamp.sec * 10 ** 9 + stamp.nanosec) / 200_000)

    def on_rows(m):
        a = np.asarray(m.data).reshape(m.layout.dim[0].size, m.layout.dim[1].size)
        for r in a:
            rows[round(r[0] / 2e-4)] = r

    def joint(key):
        return lambda m: len(m.name) == 3 and got[key].append(
            (step(m.header.stamp), np.r_[m.position, m.velocity, m.effort]))

    def point(key):
        return lambda m: got[key].append((step(m.header.stamp), np.array([m.point.x, m.point.y, m.point.z])))
    rig.node.create_subscription(Float64MultiArray, "/delta/servo/samples", on_rows, rel)
    rig.node.create_subscription(JointState, "/joint_states", joint("js"), rel)
    rig.node.create_subscription(JointState, "/controller/reference", joint("ref"), rel)
    rig.node.create_subscription(JointState, "/delta/servo/joint_feedback", joint("fb"), rel)
    rig.node.create_subscription(PointStamped, "/controller/platform", point("plat"), rel)
    rig.node.create_subscription(PointStamped, "/delta/servo/platform_position", point("true"), rel)
    rig.wait(lambda: len(rows) > 500, 30, "samples")
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(*paper_line("x").sample_uniform(1000)))
    rig.wait_status("TRACKING", 10, n0)
    rig.wait(lambda: any(x.startswith("HOLD") for x in rig.status[n0 + 1:]), 30, "the line done: HOLD")
    rig.observe(0.5, "the hold after the line")
    from delta_control.model.robot import DeltaRobot
    robot = DeltaRobot()
    fast = 0
    for key, cols in (("js", (1, 4, 10)), ("ref", (13, 16)), ("fb", (1, 4, 7)), ("plat", (1,)), ("true", (1,))):
        seen = [(k, v) for k, v in got[key] if k in rows]
        assert len(seen) > 100, (key, len(seen), len(got[key]))
        gaps = np.diff([k for k, _ in seen])
        assert np.all(gaps == gaps.min()), (key, "a message missing", sorted(set(gaps.tolist())))
        for k, v in seen:
            r = rows[k]
            if key in ("plat", "true"):
                fk = robot.forward_kinematics(r[1:4])
                tol = 1e-9 if key == "plat" else 2e-5
                assert np.abs(v - fk).max() < tol, (key, k, v, fk)
                continue
            want = np.concatenate([r[c:c + 3] for c in cols])
            if key == "ref":                      # (position, feedforward; its velocity: the reference's)
                v = np.r_[v[:3], v[6:9]]
            assert np.array_equal(v, want), (key, k, v, want)
            fast += key == "js" and np.abs(r[4:7]).max() > 1.0
    assert fast > 5, "joint_states during the line's fast part"
    d = rig.diag[SERVO_DIAG]
    assert float(d["steady_topic_periods"]) > 50 and float(d["outbox_errors"]) == 0, d
    periods = round(float(d["sim_time_s"]) * 5000)         # every tick counted once, its catch-up apart
    assert abs(periods - float(d["loop_cycles"]) - float(d["catchup_periods"])) <= 600, d   # (a run: up to 500)
    rig.wait_new_diagnostics(CONTROLLER_DIAG)
    c = rig.diag[CONTROLLER_DIAG]               # (its counts kept through the runs: no more updates
    assert 0 < float(c["ff_rate_hz"]) < 1.5 * 1000, c       # per wall second of TRACKING than 1 kHz allows)


def test_in_process_realtime_the_servos_periods_run_idle_until_the_controller_is_active_and_it_activates(rig):
    """bringup, realtime, the controller configured but not active, the drives disabled: the
    servo's periods run as idle runs (compiled, nothing commanded).  Every period is recorded
    unanswered, every joint_feedback message is the samples row at its stamp, none missing; the
    controller then activates on that feedback and holds."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rig.start_bringup(servo=dict(mode="realtime", diagnostics_rate=10.0, autostart=True),
                      controller=dict(loop_mode="realtime"))
    assert rig.transition("controller", "configure")
    rel = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    rows, fb = {}, []

    def on_rows(m):
        for r in np.asarray(m.data).reshape(m.layout.dim[0].size, m.layout.dim[1].size):
            rows[round(r[0] / 2e-4)] = r
    rig.node.create_subscription(Float64MultiArray, "/delta/servo/samples", on_rows, rel)
    rig.node.create_subscription(JointState, "/delta/servo/joint_feedback", lambda m: fb.append(
        (round((m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec) / 200_000), np.r_[m.position, m.velocity, m.effort])),
        rel)
    rig.wait(lambda: len(rows) > 3000, 30, "3000 periods recorded")
    steps = sorted(rows)
    assert np.all(np.diff(steps) == 1), "a period missing or repeated"
    assert np.isnan(np.array([rows[k][10:19] for k in steps])).all()           # nothing commanded
    seen = [(k, v) for k, v in fb if k in rows]
    assert len(seen) > 30 and np.all(np.diff([k for k, _ in seen]) == np.diff([k for k, _ in seen]).min())
    for k, v in seen:
        assert np.array_equal(v, rows[k][1:10]), (k, v, rows[k][1:10])
    rig.wait_new_diagnostics(SERVO_DIAG)
    d = rig.diag[SERVO_DIAG]
    assert d["state"] == "disabled" and float(d["steady_idle_periods"]) > 1000, d
    rig.wait_new_diagnostics(CONTROLLER_DIAG)                # the inactive controller was handed them all
    assert float(rig.diag[CONTROLLER_DIAG]["feedback_received"]) > 1000, rig.diag[CONTROLLER_DIAG]
    assert rig.transition("controller", "activate"), rig.status[-3:]
    rig.wait_status("HOLD", 10)


def test_in_process_a_stray_servo_and_stray_commands_cannot_reach_the_arm(rig):
    """A stray node publishing joint feedback 0.3 rad off and a drive state naming it, and
    effort commands of 60 N m: the controller in the servo's process reads neither, holds, and
    the drives reject and name the commands."""
    bring_up(rig, link="in_process")
    w = watch(rig)
    fb, ds, lie = _fake_servo(rig)
    stray = rig.publisher(Float64MultiArray, "/delta/servo/effort_command")
    rig.wait(lambda: stray.get_subscription_count() > 0, 10, "the servo's command reader")
    rig.wait(lambda: len(w["p"]) > 0, 30, "the true platform position")
    p0 = np.array(w["p"][-1])
    n0 = len(rig.status)
    ds.publish(lie)
    fake = JointState(name=["joint_1", "joint_2", "joint_3"], position=[0.6] * 3, velocity=[0.0] * 3, effort=[0.0] * 3)
    for _ in range(300):
        fb.publish(fake)
        stray.publish(Float64MultiArray(data=[-60.0, 60.0, -60.0]))
        rig.ex.spin_once(timeout_sec=0.002)
    rig.observe(1.2, "no FAULT or stop from the strays")
    assert not any(x.startswith(("FAULT", "STOPPING")) for x in rig.status[n0:]), rig.status[n0:]
    assert rig.status[-1].startswith("HOLD")
    moved = np.abs(np.array(w["p"][-500:]) - p0).max()
    assert moved < 0.05e-3, f"the stray moved the platform {1e3 * moved:.2f} mm"
    d = rig.diag[SERVO_DIAG]
    assert int(d["foreign_commands_rejected"]) > 0 and "/test_client" in d["foreign_publishers"], d


def test_in_process_ctrl_c_stops_under_control_and_turns_the_drives_off(rig):
    bring_up(rig, link="in_process")
    w = watch(rig)
    rig.wait(lambda: w["drive"] and w["drive"][-1]["state"] == "enabled", 10, "the drives' state: enabled")
    proc = rig.procs[0]
    assert proc.stop(signal.SIGINT, timeout=15) == 0
    log = proc.log()
    assert "exit: drives off" in log and "Traceback" not in log, log[-2000:]
    assert "IDLE: exit requested" in log
    rig.wait(lambda: w["drive"][-1]["state"] == "disabled", 10, "the drives' last state: disabled")
    assert w["drive"][-1]["brake_engaged"] == "True", w["drive"][-1]


def _stalled_mid_trajectory_is_no_fault(rig, pub, proc, traj, stall: float):
    """Publish `traj` (t, p, v, a); once it runs, stop `proc` (SIGSTOP) for `stall` s (wall):
    no FAULT, no stop, the drives stay enabled, the controller ends holding, and the servo
    counted the stall's periods as dropped from sim time (the stall was real)."""
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(*traj))
    rig.wait_status("TRACKING", 10, n0)
    rig.observe(0.6, "the approach move and the trajectory under way")
    rig.wait_new_diagnostics(SERVO_DIAG)
    dropped0 = int(rig.diag[SERVO_DIAG].get("dropped_periods", 0))
    proc.p.send_signal(signal.SIGSTOP)
    time.sleep(stall)
    proc.p.send_signal(signal.SIGCONT)
    rig.wait(lambda: any(x.startswith("HOLD") for x in rig.status[n0:]), 20, "the controller holding again")
    rig.wait_new_diagnostics(SERVO_DIAG)
    assert not any(x.startswith(("FAULT", "STOPPING")) for x in rig.status[n0:]), rig.status[n0:]
    d = rig.diag[SERVO_DIAG]
    assert d["state"] == "enabled" and int(d["dropped_periods"]) > dropped0, d


def test_in_process_a_stall_of_the_whole_process_mid_line_pauses_it_without_a_fault(rig):
    """Realtime, one process: the servo and its controller stopped together for 0.6 s while the
    line runs.  Sim time stops with them (the periods missed beyond max_catchup are dropped from
    it and counted), every period that runs is answered."""
    pub = bring_up(rig, mode="realtime", link="in_process")
    _stalled_mid_trajectory_is_no_fault(rig, pub, rig.procs[0], paper_line("x").sample_uniform(1000), 0.6)


def test_a_short_stall_of_the_servo_mid_trajectory_is_no_fault(rig):
    """Realtime, two processes: the servo stopped for 0.15 s while a trajectory runs, less than
    the controller's feedback_timeout.  The stall is dropped from sim time (max_catchup 1), the
    drives run on.  (A gentle trajectory: the 7 m/s line can abort on a loaded host's own
    hiccups in two processes.)"""
    pub = bring_up(rig, mode="realtime")
    traj = pick_and_place(center=(0.0, 0.0, 0.40), cycles=4).sample_uniform(500)
    _stalled_mid_trajectory_is_no_fault(rig, pub, rig.procs[0], traj, 0.15)
