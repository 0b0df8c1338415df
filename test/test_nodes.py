"""The two nodes as ROS processes: lockstep closed loop, validation over topics, bad input,
parameter errors, stale feedback, the drives' watchdog.  Deterministic parts use lockstep."""
import math
import signal
import subprocess
import sys

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from delta_control.tools.launch import config, node_cmd, ros_env
from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg
from delta_control.control.trajectory import paper_line


LINKS = ["topics", "in_process"]       # two processes over DDS | one process (bringup)


def bring_up(rig, mode="lockstep", link="topics", **ctrl):
    """Servo (autostart: configured and active) and controller, configured and activated
    through its lifecycle: HOLD.  link in_process: both in one process (bringup)."""
    if link == "in_process":
        rig.start_bringup(servo=dict(mode=mode, autostart=True), controller=dict(loop_mode=mode, **ctrl))
    else:
        rig.start("servo", "servo.node", ["servo.yaml"], mode=mode, autostart=True)
        rig.start("controller", "controller.node", ["controller.yaml"], loop_mode=mode, **ctrl)
    assert rig.transition("controller", "configure")
    pub = rig.publisher(MultiDOFJointTrajectory, "/controller/cartesian_trajectory")
    rig.wait(lambda: pub.get_subscription_count() > 0, 20, "the controller")
    assert rig.transition("controller", "activate"), rig.status[-3:]     # (it waits for fresh feedback itself)
    rig.wait_status("HOLD", 10)
    return pub


@pytest.mark.parametrize("link", LINKS)
def test_lockstep_closed_loop_tracks_the_7ms_line(rig, link):
    from geometry_msgs.msg import Vector3Stamped
    errs = []
    rig.node.create_subscription(Vector3Stamped, "/controller/tracking_error",
                                 lambda m: errs.append(math.hypot(m.vector.x, m.vector.y, m.vector.z)), 1000)
    pub = bring_up(rig, link=link, state_publish_rate=1000)      # every 5th period's error (default: every 50th)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait_status("TRACKING", 10, n0)
    rig.wait_status("HOLD: trajectory finished", 60, n0)
    rig.wait(lambda: len(errs) > 500, 10, "500 tracking errors")
    assert max(errs) < 1.0e-3                    # approach + 7 m/s line, full model, 0.5 kg


@pytest.mark.parametrize("link", LINKS)
def test_every_state_change_reaches_the_status_topic_however_brief(rig, link):
    """Goals of 1 um take 5 ms of sim time (~20 ms of lockstep), less than the 50 ms status period: each
    one still shows TRACKING, then HOLD: trajectory finished (then its goal reached), in that order."""
    from geometry_msgs.msg import PointStamped
    from delta_control.model.params import DeltaParams
    bring_up(rig, link=link)
    goal = rig.publisher(PointStamped, "/controller/goal")
    rig.wait(lambda: goal.get_subscription_count() > 0, 10, "the goal subscription")
    home = DeltaParams.default().home
    for k in range(6):
        g = PointStamped()
        g.header.frame_id = "delta_base"
        g.point.x, g.point.y, g.point.z = home[0] + 1e-6 * (k % 2 + 1), home[1], home[2]
        n0 = len(rig.status)
        goal.publish(g)
        rig.wait_status("HOLD: trajectory finished: goal reached", 20, n0)     # its goal checked too
        seen = [x.split(":")[0] for x in rig.status[n0:]]
        assert "TRACKING" in seen and seen.index("TRACKING") < len(seen) - 1, rig.status[n0:]


@pytest.mark.parametrize("link", LINKS)
def test_the_structured_state_says_what_the_status_line_says_with_sim_time_and_counters(rig, link):
    """~/state (DiagnosticStatus, latched): state, reason, event, sim_time_s, the trajectory's result
    (JTC's names) and counters, one per ~/status line, so that clients need not parse prefixes."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from delta_control.model.params import DeltaParams
    states = []
    rig.node.create_subscription(DiagnosticStatus, "/controller/state",
                                 lambda m: states.append({kv.key: kv.value for kv in m.values} | {"level": m.level}),
                                 QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub = bring_up(rig, link=link)
    goal = rig.publisher(PointStamped, "/controller/goal")
    rig.wait(lambda: goal.get_subscription_count() > 0, 10, "the goal subscription")
    g = PointStamped()
    g.header.frame_id = "delta_base"
    home = DeltaParams.default().home
    g.point.x, g.point.y, g.point.z = home[0] + 1e-6, home[1], home[2]
    goal.publish(g)
    rig.wait(lambda: any(x["result"] for x in states), 20, "the goal's result")
    done = [x for x in states if x["result"]]
    assert done[0]["result"] == "SUCCESSFUL" and done[0]["state"] == "HOLD" and "goal reached" in done[0]["reason"]
    assert all(not x["result"] for x in states if x["state"] == "TRACKING")        # none while it runs
    t, p, v, a = paper_line("x").sample_uniform(1000)
    p[3, 0] = np.nan
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait(lambda: any(x["event"] == "rejected" for x in states), 20, "the rejection on ~/state")
    moves = [x["state"] for x in states if x["event"] == "transition"]
    if moves[0] == "IDLE":              # configured and idle long enough to say so before activate
        moves = moves[1:]
    assert moves[:2] == ["STARTING", "HOLD"] and "TRACKING" in moves and moves[-1] == "HOLD", moves
    times = [float(x["sim_time_s"]) for x in states]
    assert times == sorted(times) and times[-1] > times[0], times
    rej = next(x for x in states if x["event"] == "rejected")
    assert rej["state"] == "HOLD" and "NaN" in rej["reason"] and rej["level"] in (1, b"\x01"), rej
    assert int(rej["rejected_count"]) == 1 and int(rej["transition_count"]) >= 4, rej
    lines = [f"{x['state']}: {x['reason']}" for x in states]
    assert lines == rig.status[-len(lines):], (lines, rig.status)


@pytest.mark.parametrize("link", LINKS)
def test_bad_trajectories_over_the_topic_are_rejected_and_the_robot_holds(rig, link):
    pub = bring_up(rig, link=link)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    bad = p.copy(); bad[3, 0] = np.nan
    cases = [(cartesian_trajectory_msg(t, bad, v, a), "NaN"),
             (cartesian_trajectory_msg(t, p, v, a, frame_id="world"), "frame_id"),
             (cartesian_trajectory_msg(t[::-1].copy(), p, v, a), "increase strictly"),
             (cartesian_trajectory_msg(t, p + [0, 0, 0.5], v, a), "not usable"),
             (cartesian_trajectory_msg([], np.zeros((0, 3))), "empty")]
    rig.expect_rejections(pub, cases)


def test_servo_rejects_malformed_effort_commands_and_keeps_running(rig):
    rig.start("servo", "servo.node", ["servo.yaml"], mode="realtime", diagnostics_rate=5.0, autostart=True)
    pub = rig.publisher(Float64MultiArray, "/delta/servo/effort_command")
    rig.wait(lambda: pub.get_subscription_count() > 0, 20, "the servo")
    rejected = lambda: int(rig.diag.get("delta_control: servo drives", {}).get("commands_rejected", 0))  # noqa: E731
    # one at a time: the servo's loop takes the newest command each period (a burst is one command)
    for i, (data, why) in enumerate((([1.0, 2.0], "expected 3"), ([1.0, 2.0, 3.0, 4.0], "expected 3"),
                                     ([math.nan, 0.0, 0.0], "non-finite"), ([0.0, math.inf, 0.0], "non-finite"))):
        pub.publish(Float64MultiArray(data=data))
        rig.wait(lambda: rejected() > i, 10, f"rejected command {i + 1} in /diagnostics")
        d = rig.diag["delta_control: servo drives"]
        assert d["state"] == "disabled" and why in d["last_rejection"], d
    assert rig.procs[0].alive()


def test_servo_killed_mid_trajectory_controller_faults_then_activates_without_jump(rig):
    """Lockstep, so that load on the test machine cannot fake or hide a gap (the realtime
    detection time is measured in bench/fault_bench.py)."""
    # drive_enable_timeout: the activate after the restart waits for the new servo's endpoints,
    # which a loaded host can take seconds to discover
    pub = bring_up(rig, mode="lockstep", lockstep_feedback_timeout=0.5, drive_enable_timeout=8.0)
    servo = rig.procs[0]
    t, p, v, a = paper_line("x").sample_uniform(1000)
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))              # long approach move first
    rig.wait_status("TRACKING", 10, n0)
    rig.observe(0.2, "the trajectory under way before the servo dies")
    servo.kill()                                                   # SIGKILL mid-trajectory
    s = rig.wait_status("FAULT", 10, n0)
    assert "stale feedback" in s and "commands stopped" in s
    # the servo comes back (a new process: drives disabled, robot at home); reset re-seeds from it
    rig.start("servo2", "servo.node", ["servo.yaml"], mode="lockstep", autostart=True)
    rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the FAULT to deactivate the controller")
    rig.wait(lambda: rig.lifecycle_state("mujoco_servo") == "active", 30, "the new servo active")
    n1 = len(rig.status)
    assert rig.transition("controller", "activate"), (rig.status[-3:], rig.procs[1].log()[-2000:])  # resets the FAULT
    rig.wait_status("HOLD: fault reset", 10, n1)
    rig.observe(1.0, "no FAULT after the reset")
    assert not any(s.startswith("FAULT") for s in rig.status[n1:])
    # no jump: the new reference is the restarted robot's measured position (home), and it holds
    from geometry_msgs.msg import Vector3Stamped
    errs = []
    rig.node.create_subscription(Vector3Stamped, "/controller/tracking_error",
                                 lambda m: errs.append(math.hypot(m.vector.x, m.vector.y, m.vector.z)), 100)
    rig.wait(lambda: len(errs) > 100, 20, "100 tracking errors")
    assert max(errs) < 0.1e-3


def test_controller_killed_drives_watchdog_brakes_and_need_an_explicit_activate(rig):
    bring_up(rig, mode="realtime")
    ctrl = rig.procs[1]
    rig.observe(0.5, "holding before the controller dies")
    ctrl.kill()
    rig.wait(lambda: rig.diag.get("delta_control: servo drives", {}).get("state") == "fault", 15, "drive fault")
    d = rig.diag["delta_control: servo drives"]
    assert "command timeout" in d["fault_reason"] and d["brake_engaged"] == "True"
    # a restarted controller: configuring it leaves the drives faulted and braked; only the
    # explicit activate resets them, and says so
    rig.start("controller2", "controller.node", ["controller.yaml"], loop_mode="realtime")
    assert rig.await_restarted("controller") == "unconfigured"
    assert rig.transition("controller", "configure")
    rig.observe(2.0, "the drives' fault staying latched while a new controller is configured")
    assert rig.diag["delta_control: servo drives"]["state"] == "fault"
    n0 = len(rig.status)
    assert rig.transition("controller", "activate"), rig.status[-3:]
    rig.wait_status("HOLD: fault reset", 10, n0)


@pytest.mark.parametrize("module,override,key", [
    ("servo.node", "robot.l1:=-0.171", "robot.l1"),
    ("controller.node", "update_rate:=5000", None),
    ("controller.node", "dynamics_rate:=3000", "dynamics_rate"),
    ("controller.node", "gains.joint_1.p:=-5.0", "gains.joint_1"),
    ("servo.node", "drive.fault_action:=explode", "drive.fault_action"),
])
def test_invalid_parameters_exit_at_start_naming_the_key(module, override, key):
    node = {"servo.node": "mujoco_servo", "controller.node": "controller"}[module]
    files = ["servo.yaml"] if node == "mujoco_servo" else ["controller.yaml"]
    cmd = node_cmd(module, [config(f) for f in files]) + ["-p", f"{node}:{override}"]
    if key is None:             # a valid override: the node starts; stop it
        p = subprocess.Popen(cmd, env=ros_env(199), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            out = p.communicate(timeout=4)[0]
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGINT)
            out = p.communicate(timeout=10)[0]
        assert "invalid parameters" not in out
        return
    r = subprocess.run(cmd, env=ros_env(199), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "invalid parameters" in r.stderr and key in r.stderr, r.stderr


@pytest.mark.parametrize("module,node,files,key", [("servo.node", "mujoco_servo", ["servo.yaml"], "mode"),
                                                   ("bringup", "controller", ["servo.yaml", "controller.yaml"],
                                                    "loop_mode")])
def test_a_plain_override_the_parameter_file_would_shadow_exits_2_naming_the_prefixed_form(module, node, files, key):
    """rcl applies the -p of no node to the first parameter-file section of every node, so a
    node's own section in a later file wins over it: the plain `-p loop_mode:=lockstep` would be
    ignored without a word."""
    cmd = [sys.executable, "-m", f"delta_control.ros.{module}", "--ros-args"]
    for f in ["delta.yaml", *files]:
        cmd += ["--params-file", str(config(f))]
    r = subprocess.run(cmd + ["-p", f"{key}:=lockstep"], env=ros_env(198), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"-p {key}:=..." in r.stderr and f"{node}:{key}:=..." in r.stderr, r.stderr


def test_an_unknown_parameter_is_refused_naming_the_closest_one(rig):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    bring_up(rig)
    req = SetParameters.Request(parameters=[Parameter(name="gains.joint_1.pp", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=5.0))])
    r = rig.call(SetParameters, "/controller/set_parameters", req).results[0]
    assert not r.successful and "no parameter 'gains.joint_1.pp'" in r.reason and "'gains.joint_1.p'" in r.reason, r


def test_burst_of_trajectories_keeps_the_controller_responsive(rig):
    pub = bring_up(rig, mode="lockstep")
    t, p, v, a = paper_line("x").sample_uniform(100)
    bad = p.copy(); bad[2, 2] = np.nan
    msgs = [cartesian_trajectory_msg(t, p, v, a), cartesian_trajectory_msg(t, bad, v, a)]
    for k in range(300):
        pub.publish(msgs[k % 2])
        rig.ex.spin_once(timeout_sec=0)
    rig.wait(lambda: rig.status and rig.status[-1].startswith(("HOLD", "TRACKING")), 60, "controller settles")
    assert not any(s.startswith("FAULT") for s in rig.status)
    assert rig.lifecycle_state("controller") == "active"                       # still answers services


def test_joint_trajectory_with_wrong_names_lengths_or_efforts_is_rejected(rig):
    from trajectory_msgs.msg import JointTrajectory
    from delta_control.ros.plumbing.msgs import joint_trajectory_msg
    bring_up(rig, mode="lockstep")
    pub = rig.publisher(JointTrajectory, "/controller/joint_trajectory")
    rig.wait(lambda: pub.get_subscription_count() > 0, 10, "joint trajectory subscriber")
    q = np.zeros((3, 3)) + 0.07
    with_effort = joint_trajectory_msg([0.1, 0.2, 0.3], q, names=("joint_1", "joint_2", "joint_3"))
    with_effort.points[1].effort = [1.0, 0.0, 0.0]
    for msg, why in ((joint_trajectory_msg([0.1, 0.2, 0.3], q, names=("a", "b", "c")), "joint_names"),
                     (joint_trajectory_msg([0.1, 0.2, 0.3], np.zeros((3, 2)), names=("joint_1", "joint_2", "joint_3")), "3 values"),
                     (with_effort, "effort fields are currently not supported")):
        n0 = len(rig.status)
        pub.publish(msg)
        rig.wait(lambda: any("rejected" in s for s in rig.status[n0:]), 10, why)
        assert why in next(s for s in rig.status[n0:] if "rejected" in s)


def test_start_order_controller_first_servo_later(rig):
    ctrl = rig.start("controller", "controller.node", ["controller.yaml"], loop_mode="realtime")
    assert rig.transition("controller", "configure")
    assert not rig.transition("controller", "activate")                # nothing to hold yet: refused ...
    s = rig.wait_status("IDLE: activate refused", 10)
    assert "no joint feedback" in s, s                                  # ... saying why
    assert rig.lifecycle_state("controller") == "inactive"
    rig.start("servo", "servo.node", ["servo.yaml"], mode="realtime", autostart=True)
    rig.wait(lambda: rig.lifecycle_state("mujoco_servo") == "active", 30, "the servo active")
    assert rig.transition("controller", "activate"), rig.status[-3:]
    rig.wait_status("HOLD", 10)
    assert ctrl.alive()


def test_payload_beyond_the_model_is_reported_in_the_status(rig):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    bring_up(rig, mode="lockstep")
    n0 = len(rig.status)
    req = SetParameters.Request(parameters=[Parameter(name="robot.payload", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=3.0))])
    r = rig.call(SetParameters, "/mujoco_servo/set_parameters", req)
    assert r.results[0].successful
    s = rig.wait_status("HOLD: model mismatch", 30, n0)
    assert "payload" in s
    # the controller's model takes the payload live too: its gravity feedforward carries the load
    n1 = len(rig.status)
    assert _set(rig, "controller", "robot.payload", 3.0).successful
    rig.wait_status("HOLD: model mismatch cleared", 30, n1)
    assert not any(x.startswith("FAULT") for x in rig.status[n0:])


def test_the_right_payload_is_not_reported_as_a_mismatch_after_the_7ms_line(rig):
    """The fast line leaves ~1.5 N m in the integral; with the model's payload right it unwinds in
    HOLD, and no 'model mismatch' is said."""
    pub = bring_up(rig, mode="lockstep")
    n0 = len(rig.status)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait_status("HOLD: trajectory finished: goal reached", 60, n0)
    rig.observe(4.0, "no model-mismatch notice in 2 s of HOLD and more")
    assert not any("model mismatch" in x for x in rig.status[n0:]), rig.status[n0:]


@pytest.mark.parametrize("rate", [1000, 5000])
def test_state_topics_publish_at_state_publish_rate_in_sim_time(rig, rate):
    """Each state group goes out at state_publish_rate, measured on the messages' stamps (sim
    time: lockstep makes it exact): 1 kHz by default, every period at update_rate (it once sent
    /joint_states only).  The rate is what 400 consecutive messages span."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    got = {"ref": [], "plat": [], "js": []}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    def stamp(key):
        return lambda m: (key != "js" or len(m.name) == 3) and got[key].append(
            m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec)
    rig.node.create_subscription(JointState, "/controller/reference", stamp("ref"), qos)
    rig.node.create_subscription(PointStamped, "/controller/platform", stamp("plat"), qos)
    rig.node.create_subscription(JointState, "/joint_states", stamp("js"), qos)
    bring_up(rig, mode="lockstep", state_publish_rate=rate)
    rig.wait(lambda: all(len(v) > 400 for v in got.values()), 60, "400 messages of each group")
    for key, stamps in got.items():
        s = np.array(stamps[-400:])
        measured = 1e9 * (len(s) - 1) / (s[-1] - s[0])
        assert measured == pytest.approx(rate, rel=1e-6), (key, measured)


def test_a_parameter_that_cannot_change_live_is_refused_not_silently_ignored(rig):
    """`ros2 param set /controller update_rate 7` used to answer successful and change nothing;
    read-only parameters are now refused by rclpy with the reason."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters
    bring_up(rig)
    req = SetParameters.Request(parameters=[
        Parameter(name="update_rate", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=7)),
        Parameter(name="loop_mode", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="realtime")),
        Parameter(name="mode", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="nonsense"))])
    r = rig.call(SetParameters, "/controller/set_parameters", req)
    assert [x.successful for x in r.results] == [False, False, False], r.results
    assert all("read-only" in x.reason for x in r.results[:2]), r.results
    assert "mode: one of ['pid', 'pid_ff', 'computed_torque']" in r.results[2].reason, r.results[2]
    d = rig.call(DescribeParameters, "/controller/describe_parameters",
                 DescribeParameters.Request(names=["gains.joint_1.p", "torque_margin"])).descriptors
    assert "proportional gain" in d[0].description and d[1].additional_constraints == "[0, 1]", d


@pytest.mark.parametrize("link", LINKS)
def test_pid_gains_change_live_validated_and_applied_and_bad_ones_are_refused(rig, link):
    """The gains are live: a valid one is applied between two ticks (the controller's diagnostics
    report the gains it uses) while it holds; an invalid one is refused naming the key."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def setp(name, value):
        req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        return rig.call(SetParameters, "/controller/set_parameters", req).results[0]
    bring_up(rig, link=link, diagnostics_rate=10.0)
    r = setp("gains.joint_2.p", 2500.0)
    assert r.successful, r.reason
    rig.wait(lambda: "p=2500 " in rig.diag.get("delta_control: controller", {}).get("gains_joint_2", ""), 10,
             "the new gain in the controller's diagnostics")
    assert rig.diag["delta_control: controller"]["gains_joint_1"].startswith("p=3000 ")
    bad = setp("gains.joint_2.i_clamp", -1.0)
    assert not bad.successful and "gains.joint_2.i_clamp" in bad.reason, bad.reason
    rig.wait_new_diagnostics("delta_control: controller")
    assert "i_clamp=20 " in rig.diag["delta_control: controller"]["gains_joint_2"]
    assert rig.status[-1].startswith("HOLD"), rig.status[-3:]


def _set(rig, node, name, value):
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import Parameter as P
    from rcl_interfaces.srv import SetParameters
    req = SetParameters.Request(parameters=[Parameter(name=name, value=P(name, value=value).get_parameter_value())])
    return rig.call(SetParameters, f"/{node}/set_parameters", req).results[0]


def test_live_parameters_apply_between_ticks_or_are_refused_with_the_reason(rig):
    """`ros2 param set` on each live group: mode (not while TRACKING), joint limits (only
    tighter than the robot's), constraints (an abort with the reason on ~/status), the drives'
    torque limit (not above their rating) and watchdog; read-only ones refused."""
    pub = bring_up(rig, diagnostics_rate=10.0)
    ctrl = "delta_control: controller"
    assert _set(rig, "controller", "mode", "pid").successful
    rig.wait(lambda: rig.diag.get(ctrl, {}).get("mode") == "pid", 10, "mode pid in the diagnostics")
    assert _set(rig, "controller", "mode", "pid_ff").successful
    # joint limits: tighter applies to the next target, looser than the robot is refused
    bad = _set(rig, "controller", "joint_limits.joint_1.max_velocity", 100.0)
    assert not bad.successful and "exceeds the robot's 50" in bad.reason, bad.reason
    assert _set(rig, "controller", "joint_limits.joint_1.max_velocity", 0.5).successful
    t, p, v, a = paper_line("x").sample_uniform(1000)
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    s = rig.wait_status("HOLD: cartesian trajectory rejected", 20, n0)
    assert "joint 1 speed" in s and "the limit 0.5 rad/s" in s, s
    assert _set(rig, "controller", "joint_limits.joint_1.max_velocity", 50.0).successful
    # mode cannot change while TRACKING
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p, v, a))
    rig.wait_status("TRACKING", 20, n0)
    r = _set(rig, "controller", "mode", "pid")
    assert not r.successful and "cannot change while TRACKING" in r.reason, r.reason
    rig.wait_status("HOLD: trajectory finished: goal reached", 60, n0)
    # a path tolerance set live aborts the next trajectory to a stop on its path
    assert _set(rig, "controller", "constraints.cartesian.trajectory", 1e-6).successful
    n0 = len(rig.status)
    pub.publish(cartesian_trajectory_msg(t, p[::-1].copy(), -v[::-1], a[::-1].copy()))     # the line back
    s = rig.wait_status("HOLD: stopped on the path after an abort", 60, n0)
    assert "constraints.cartesian.trajectory 0.001 mm" in s, s
    assert any(x.startswith("TRACKING: aborted") for x in rig.status[n0:]), rig.status[n0:]
    assert not any(x.startswith("FAULT") for x in rig.status[n0:])
    # the drives: torque limit at most their rating, watchdog live, the encoder read-only
    bad = _set(rig, "mujoco_servo", "drive.torque_limit", 100.0)
    assert not bad.successful and "robot.drive_torque_limit" in bad.reason, bad.reason
    assert _set(rig, "mujoco_servo", "drive.torque_limit", 40.0).successful
    assert _set(rig, "mujoco_servo", "drive.command_timeout", 0.01).successful
    ro = _set(rig, "mujoco_servo", "drive.encoder_counts", 4096)
    assert not ro.successful and "read-only" in ro.reason, ro.reason
    assert rig.status[-1].startswith("HOLD"), rig.status[-3:]


@pytest.mark.parametrize("link", LINKS)
def test_the_lifecycle_round_trip_and_shutdown(rig, link):
    """deactivate: IDLE, drives off; cleanup: the controller's topics are gone; configure +
    activate: HOLD again; shutdown: the process exits 0 with the drives off."""
    pub = bring_up(rig, link=link, diagnostics_rate=10.0)
    drives = "delta_control: servo drives"
    assert rig.transition("controller", "deactivate")
    rig.wait(lambda: rig.diag.get(drives, {}).get("state") == "disabled", 10, "drives off")
    assert rig.status[-1].startswith("IDLE") and rig.lifecycle_state("controller") == "inactive"
    assert rig.transition("controller", "cleanup")
    rig.wait(lambda: pub.get_subscription_count() == 0, 10, "the trajectory subscription to go")
    assert rig.lifecycle_state("controller") == "unconfigured"
    assert not rig.transition("controller", "activate")              # not from unconfigured: refused, still up
    assert rig.procs[-1].alive() and rig.lifecycle_state("controller") == "unconfigured"
    n0 = len(rig.status)
    assert rig.transition("controller", "configure") and rig.transition("controller", "activate")
    rig.wait_status("HOLD", 10, n0)
    rig.wait(lambda: rig.diag.get(drives, {}).get("state") == "enabled", 10, "drives on again")
    assert rig.transition("controller", "shutdown")
    if link == "topics":
        rig.wait(lambda: not rig.procs[1].alive(), 10, "the controller to exit")
        assert rig.procs[1].p.returncode == 0
    else:                                     # one process: the servo in it runs on, its drives off
        rig.wait(lambda: rig.lifecycle_state("controller") == "finalized", 10, "the controller finalized")
        assert rig.procs[0].alive()
    rig.wait(lambda: rig.diag.get(drives, {}).get("state") == "disabled", 10, "drives off after shutdown")


@pytest.mark.parametrize("state", ["unconfigured", "inactive", "active"])
def test_ctrl_c_in_every_lifecycle_state_stops_cleanly(rig, state):
    import signal as sig
    rig.start("servo", "servo.node", ["servo.yaml"], mode="lockstep", autostart=True)
    ctrl = rig.start("controller", "controller.node", ["controller.yaml"], loop_mode="lockstep")
    rig.lifecycle_state("controller")                                 # up and answering
    if state != "unconfigured":
        assert rig.transition("controller", "configure")
    if state == "active":
        assert rig.transition("controller", "activate"), rig.status[-3:]
    assert rig.lifecycle_state("controller") == state
    assert ctrl.stop(sig.SIGINT, timeout=15) == 0
    log = ctrl.log()
    assert "Traceback" not in log and f"lifecycle state at exit: {state}" in log, log[-2000:]
    if state == "active":
        assert "exit: drives off" in log
    servo = rig.procs[0]
    assert servo.stop(sig.SIGINT, timeout=15) == 0 and "Traceback" not in servo.log()


@pytest.mark.parametrize("link", LINKS)
def test_a_flood_of_parameter_requests_is_answered_every_one(rig, link):
    """1000 SetParameters at 200/s while holding: every request answered, the last value in force.
    (A client with rclpy's default service QoS, KEEP_LAST 10, loses responses it takes too late:
    that, not the node, was where 604 of 1000 went.)"""
    import time
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.qos import QoSProfile
    bring_up(rig, link=link)
    cli = rig.node.create_client(SetParameters, "/controller/set_parameters", qos_profile=QoSProfile(depth=1000))
    rig.wait(cli.service_is_ready, 20, "the parameter service")
    futs, t0 = [], time.monotonic()
    for k in range(1000):
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=3000.0 + k % 7)
        futs.append(cli.call_async(SetParameters.Request(parameters=[Parameter(name="gains.joint_1.p", value=value)])))
        while time.monotonic() < t0 + (k + 1) / 200:
            rig.ex.spin_once(timeout_sec=0.001)
    rig.wait(lambda: all(f.done() for f in futs), 60, "every answer")
    assert all(f.result().results[0].successful for f in futs)
    got = rig.call(GetParameters, "/controller/get_parameters", GetParameters.Request(names=["gains.joint_1.p"]))
    assert got.values[0].double_value == 3000.0 + 999 % 7
    assert rig.status[-1].startswith("HOLD")


def test_with_the_servo_frozen_activate_is_refused_with_the_reason_and_the_node_answers_meanwhile(rig):
    """The servo stopped (SIGSTOP) under a configured controller: activate waits for fresh
    feedback within drive_enable_timeout only, and is refused saying why; parameter requests sent
    while it waits are answered before it is (the transition holds its own callback group).  The
    lifecycle is rclpy's own: every one of its services is there."""
    import signal as sig
    from rcl_interfaces.srv import GetParameters
    from lifecycle_msgs.srv import ChangeState
    servo = rig.start("servo", "servo.node", ["servo.yaml"], mode="realtime", autostart=True)
    rig.start("controller", "controller.node", ["controller.yaml"], loop_mode="realtime", drive_enable_timeout=2.0)
    assert rig.transition("controller", "configure")
    names = {n for n, _ in rig.node.get_service_names_and_types()}
    for s in ("change_state", "get_state", "get_available_states", "get_available_transitions",
              "get_transition_graph"):
        assert f"/controller/{s}" in names and f"/mujoco_servo/{s}" in names, s
    assert "/controller/transition_event" in {t for t, _ in rig.node.get_topic_names_and_types()}
    rig.wait(lambda: rig.lifecycle_state("mujoco_servo") == "active", 30, "the servo active")
    servo.p.send_signal(sig.SIGSTOP)
    try:
        rig.observe(0.7, "the servo's feedback going stale (older than 0.5 s)")
        cli = rig.client(ChangeState, "/controller/change_state")
        req = ChangeState.Request()
        req.transition.label = "activate"
        activate = cli.call_async(req)
        params = rig.client(GetParameters, "/controller/get_parameters")
        answered_before = 0
        while not activate.done():
            f = params.call_async(GetParameters.Request(names=["update_rate"]))
            rig.wait(lambda: f.done() or activate.done(), 10, "an answer")
            answered_before += f.done() and not activate.done()
        assert not activate.result().success
        assert answered_before >= 3, answered_before
        s = rig.wait_status("IDLE: activate refused", 10)
        assert "no joint feedback" in s, s
    finally:
        servo.p.send_signal(sig.SIGCONT)
