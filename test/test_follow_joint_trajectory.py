"""~/follow_joint_trajectory as MoveIt uses it: an rclpy ActionClient sends control_msgs
FollowJointTrajectory goals to the controller (lockstep, both nodes in one process) and gets
joint_trajectory_controller's result codes; ~/controller_state and /tf are published."""
import numpy as np
import pytest

# (control_msgs is built by make venv, interfaces/build.py: a missing one fails here, it is not skipped)
from builtin_interfaces.msg import Duration  # noqa: E402
from control_msgs.action import FollowJointTrajectory  # noqa: E402
from control_msgs.msg import JointTolerance, JointTrajectoryControllerState  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from delta_control.model.robot import DeltaRobot  # noqa: E402

from test_nodes import bring_up  # noqa: E402

R = FollowJointTrajectory.Result
ROBOT = DeltaRobot()
NAMES = list(ROBOT.params.joint_names)


def _goal(qs, dt=0.25, names=NAMES, path_tolerance=(), goal_tolerance=()):
    """A joint trajectory through the joint positions qs (rad), at rest at each end."""
    g = FollowJointTrajectory.Goal()
    g.trajectory = JointTrajectory(joint_names=list(names))
    for k, q in enumerate(qs):
        t = k * dt
        g.trajectory.points.append(JointTrajectoryPoint(positions=[float(x) for x in q], velocities=[0.0] * 3,
                                                        time_from_start=Duration(sec=int(t), nanosec=int(t % 1 * 1e9))))
    g.path_tolerance, g.goal_tolerance = list(path_tolerance), list(goal_tolerance)
    return g


def _send(rig, client, goal, timeout=30.0, feedback=None):
    fut = client.send_goal_async(goal, feedback_callback=feedback)
    rig.wait(lambda: fut.done(), 10, "the goal's answer")
    handle = fut.result()
    assert handle.accepted
    res = handle.get_result_async()
    rig.wait(lambda: res.done(), timeout, "the goal's result")
    return handle, res.result()


@pytest.fixture
def moveit(rig):
    bring_up(rig, link="in_process")
    client = ActionClient(rig.node, FollowJointTrajectory, "/controller/follow_joint_trajectory")
    assert client.wait_for_server(timeout_sec=20)
    # its feedback and status topics matched too (wait_for_server looks at the services only)
    rig.wait(lambda: rig.node.count_publishers("/controller/follow_joint_trajectory/_action/feedback") > 0
             and rig.node.count_publishers("/controller/follow_joint_trajectory/_action/status") > 0, 10,
             "the action's topics")
    return client


def _home_q():
    return np.array(ROBOT.inverse_kinematics(np.array(ROBOT.params.home)))


def test_a_good_goal_moves_the_arm_and_succeeds_with_feedback(rig, moveit):
    got = []
    rig.node.create_subscription(JointTrajectoryControllerState, "/controller/controller_state", got.append, 10)
    q0 = _home_q()
    q1 = q0 + np.array([0.05, -0.03, 0.02])
    feedback = []
    _handle, r = _send(rig, moveit, _goal([q0, q1]), feedback=lambda m: feedback.append(m.feedback))
    assert r.status == 4 and r.result.error_code == R.SUCCESSFUL, (r.status, r.result.error_string, rig.status[-4:])
    assert "goal reached" in r.result.error_string
    assert feedback and list(feedback[-1].joint_names) == NAMES
    since = [f.desired.time_from_start.sec + f.desired.time_from_start.nanosec * 1e-9 for f in feedback]
    # from acceptance, the time along the 0.25 s trajectory (feedback at 20 Hz of wall time: lockstep on an idle
    # host runs faster than real time, so the last one can come ~0.1 s of sim time before the end)
    assert since == sorted(since) and since[-1] > 0.1, since
    assert all(len(f.desired.accelerations) == 3 for f in feedback)
    assert max(np.abs(f.desired.accelerations).max() for f in feedback) > 0.1   # (the reference's, not zeros)
    rig.wait(lambda: got, 10, "~/controller_state")
    st = got[-1]
    assert list(st.joint_names) == NAMES and st.speed_scaling_factor == 1.0
    assert len(st.reference.accelerations) == 3
    assert np.abs(np.array(st.feedback.positions) - q1).max() < 0.005          # it went there
    assert st.header.stamp.sec + st.header.stamp.nanosec * 1e-9 > 0           # sim time


def test_a_goal_naming_a_wrong_joint_is_aborted_with_invalid_joints(rig, moveit):
    q0 = _home_q()
    _h, r = _send(rig, moveit, _goal([q0, q0 + 0.01], names=["joint_1", "joint_2", "elbow"]))
    assert r.status == 6 and r.result.error_code == R.INVALID_JOINTS, r.result.error_string
    assert "elbow" in r.result.error_string


def test_a_tolerance_naming_an_unknown_joint_is_logged_and_the_defaults_apply(rig, moveit):
    """As JTC: the goal runs with the parameters' tolerances (a 1e-6 rad position tolerance on a
    real joint in the same list is not applied either), and the log says why."""
    q0 = _home_q()
    tol = [JointTolerance(name="joint_1", position=1e-6), JointTolerance(name="wrist", position=0.1)]
    _h, r = _send(rig, moveit, _goal([q0, q0 + np.array([0.05, -0.03, 0.02])], path_tolerance=tol))
    assert r.status == 4 and r.result.error_code == R.SUCCESSFUL, r.result.error_string
    log = rig.procs[0].log()
    assert "'wrist' in goal.path_tolerance does not exist; using the default tolerances" in log, log[-2000:]


def test_the_goals_path_velocity_tolerance_aborts_it(rig, moveit):
    q0 = _home_q()
    tight = [JointTolerance(name=n, velocity=1e-6) for n in NAMES]
    _h, r = _send(rig, moveit, _goal([q0, q0 + np.array([0.2, -0.1, 0.1])], dt=0.3, path_tolerance=tight))
    assert r.status == 6 and r.result.error_code == R.PATH_TOLERANCE_VIOLATED, r.result.error_string
    assert "velocity" in r.result.error_string and "path_tolerance 1e-06 rad/s" in r.result.error_string
    rig.wait_last_status("HOLD")


def test_a_goal_outside_the_joint_limits_is_aborted_with_invalid_goal_and_the_arm_holds(rig, moveit):
    q0 = _home_q()
    far = q0 + np.array([2.5, 0.0, 0.0])                 # past the joint stop, and 10 rad/s in 0.25 s
    _h, r = _send(rig, moveit, _goal([q0, far]))
    assert r.status == 6 and r.result.error_code == R.INVALID_GOAL, r.result.error_string
    assert r.result.error_string                          # says what and where
    rig.wait_last_status("HOLD")


def test_the_goals_own_path_tolerance_aborts_it_on_its_path(rig, moveit):
    q0 = _home_q()
    tight = [JointTolerance(name=n, position=1e-6) for n in NAMES]     # no real arm follows this closely
    _h, r = _send(rig, moveit, _goal([q0, q0 + np.array([0.2, -0.1, 0.1])], dt=0.3, path_tolerance=tight))
    assert r.status == 6 and r.result.error_code == R.PATH_TOLERANCE_VIOLATED, r.result.error_string
    rig.wait_last_status("HOLD")


def test_cancel_stops_on_the_path_and_holds(rig, moveit):
    q0 = _home_q()
    fut = moveit.send_goal_async(_goal([q0, q0 + np.array([0.3, -0.2, 0.2])], dt=10.0))   # long: lockstep runs faster than real time
    rig.wait(lambda: fut.done(), 10, "the goal's answer")
    handle = fut.result()
    rig.wait(lambda: any(s.startswith("TRACKING") for s in rig.status), 10, "tracking")
    rig.observe(0.3, "the goal moving before its cancel")
    c = handle.cancel_goal_async()
    rig.wait(lambda: c.done(), 10, "the cancel's answer")
    res = handle.get_result_async()
    rig.wait(lambda: res.done(), 20, "the result")
    assert res.result().status == 5, (res.result().status, res.result().result.error_string)     # CANCELED
    rig.wait_last_status("HOLD: stopped on the path")
    assert any("stopping on the path" in s for s in rig.status), rig.status[-5:]


def test_a_new_goal_preempts_the_running_one_and_an_invalid_one_does_not(rig, moveit):
    q0 = _home_q()
    f1 = moveit.send_goal_async(_goal([q0, q0], dt=10.0))         # holds q0 for 10 s: a goal from q0 continues it
    rig.wait(lambda: f1.done(), 10, "the first goal's answer")
    r1 = f1.result().get_result_async()
    rig.wait(lambda: any(s.startswith("TRACKING") for s in rig.status), 10, "tracking")
    _h, bad = _send(rig, moveit, _goal([q0, q0 + 3.0]))          # leaves the joint limits
    assert bad.result.error_code == R.INVALID_GOAL and not r1.done(), bad.result.error_string   # the first runs on
    assert "limits" in bad.result.error_string, bad.result.error_string
    _h2, r2 = _send(rig, moveit, _goal([q0, q0 + np.array([0.02, 0.0, 0.0])]))
    rig.wait(lambda: r1.done(), 10, "the first goal's result")
    assert r2.result.error_code == R.SUCCESSFUL, r2.result.error_string
    first = r1.result()                                            # ended with JTC's code and words
    assert first.status == 6 and first.result.error_code == R.INVALID_GOAL
    assert first.result.error_string == "Current goal preempted by new incoming action."     # jazzy's


def test_the_platform_frame_is_on_tf_at_the_measured_point(rig, moveit):
    """/tf (every moving joint) and /tf_static (the fixed ones), composed as tf2 would from
    delta_base down the tree to platform: the platform's point, in the base frame."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage
    moving, static = [], []
    rig.node.create_subscription(TFMessage, "/tf", moving.append, 10)
    rig.node.create_subscription(TFMessage, "/tf_static", static.append,
                                 QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    rig.wait(lambda: moving and static, 10, "/tf and /tf_static")

    def matrix(q):
        x, y, z, w = q.x, q.y, q.z, q.w
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    edges = {t.child_frame_id: (t.header.frame_id, matrix(t.transform.rotation),
                                np.array([t.transform.translation.x, t.transform.translation.y,
                                          t.transform.translation.z]))
             for m in (*static, moving[-1]) for t in m.transforms}
    R, p, frame = np.eye(3), np.zeros(3), "platform"
    while frame != "delta_base":                         # child -> parent, up to the base frame
        parent, Rp, tp = edges[frame]
        R, p, frame = Rp @ R, Rp @ p + tp, parent
    assert np.linalg.norm(p - np.array(ROBOT.params.home)) < 0.002 and np.allclose(R, np.eye(3), atol=1e-6)


def test_trajectory_publisher_wait_sends_a_joint_trajectory_as_an_action_goal(rig, moveit, tmp_path):
    import subprocess
    import sys
    home = np.array(ROBOT.params.home)
    pts = tmp_path / "two.csv"                      # from where the arm holds: a joint goal has no approach move
    pts.write_text("\n".join(",".join(f"{c:.6f}" for c in p) for p in (home, home + [0.03, 0.0, 0.0])) + "\n")
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.trajectory_publisher", "waypoints", str(pts),
                        "--joint-space", "--wait", "--timeout", "60"], env=rig.env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, (r.stdout[-1500:], r.stderr[-1500:])
    assert "goal accepted on /controller/follow_joint_trajectory" in r.stdout and "error_code 0" in r.stdout


def test_a_goal_that_ends_before_now_is_aborted_with_old_header_timestamp(rig, moveit):
    q0 = _home_q()
    g = _goal([q0, q0 + 0.01])
    rig.wait(lambda: float(rig.diag.get("delta_control: servo drives", {}).get("sim_time_s", 0)) > 1.0, 20, "sim time")
    g.trajectory.header.stamp.nanosec = 1000              # 1 us of sim time: it ended long ago
    _h, r = _send(rig, moveit, g)
    assert r.status == 6 and r.result.error_code == R.OLD_HEADER_TIMESTAMP, r.result.error_string


def test_a_goal_is_rejected_while_the_controller_is_not_active(rig, moveit):
    assert rig.transition("controller", "deactivate")
    q0 = _home_q()
    fut = moveit.send_goal_async(_goal([q0, q0 + 0.01]))
    rig.wait(lambda: fut.done(), 10, "the goal's answer")
    assert not fut.result().accepted                     # as JTC: no goal while the controller is not running
    assert rig.lifecycle_state("controller") == "inactive"


def test_deactivating_the_controller_under_a_running_goal_aborts_it_with_the_reason(rig, moveit):
    """A careless operator: `ros2 lifecycle set /controller deactivate` while MoveIt's goal runs."""
    q0 = _home_q()
    fut = moveit.send_goal_async(_goal([q0, q0 + np.array([0.3, -0.2, 0.2])], dt=10.0))
    rig.wait(lambda: fut.done(), 10, "the goal's answer")
    res = fut.result().get_result_async()
    rig.wait(lambda: any(s.startswith("TRACKING") for s in rig.status), 10, "tracking")
    assert rig.transition("controller", "deactivate")
    rig.wait(lambda: res.done(), 20, "the goal's result")
    r = res.result()
    assert r.status == 6 and r.result.error_code == R.INVALID_GOAL, (r.status, r.result.error_string)
    assert r.result.error_string == "Current goal cancelled during deactivate transition.", r.result.error_string
    rig.wait_status("IDLE", 20)                          # the arm stopped under control meanwhile


def _dense_goal(t, q, qd, qdd):
    g = FollowJointTrajectory.Goal()
    g.trajectory = JointTrajectory(joint_names=NAMES)
    for k in range(len(t)):
        ns = int(round(t[k] * 1e9))
        g.trajectory.points.append(JointTrajectoryPoint(
            positions=[float(x) for x in q[k]], velocities=[float(x) for x in qd[k]],
            accelerations=[float(x) for x in qdd[k]], time_from_start=Duration(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)))
    return g


@pytest.mark.parametrize("first_point", ["as_seen", "none"])
def test_a_second_clients_goal_preempts_a_fast_goal_without_a_fault(rig, moveit, first_point):
    """MoveIt replanning: while a fast joint-space goal runs (7 m/s in Cartesian space, ~40 rad/s
    on a joint), a second client sends a goal from the reference it saw on ~/controller_state (or
    one with no point at t = 0: "from wherever you are").  It is validated against one instant and
    starts 50 ms later, from the reference of that period: no jump, no FAULT; the first goal ends
    ABORTED with JTC's words, the second SUCCEEDED."""
    from delta_control.control.trajectory import paper_line
    from delta_control.model import kinematics as kin
    P = ROBOT.params
    t, p, v, a = paper_line("x", center=P.home, length=0.35).sample_uniform(200)
    qdd, qd, legs = kin.joint_accelerations(P, p, v, a)
    q = legs.theta1
    _h, r = _send(rig, moveit, _goal([_home_q(), q[0]], dt=1.0))         # to the line's start
    assert r.result.error_code == R.SUCCESSFUL, r.result.error_string
    seen = []
    rig.node.create_subscription(JointTrajectoryControllerState, "/controller/controller_state", seen.append, 10)
    # the second client discovered before the fast goal goes (lockstep can run the whole line while a new
    # client is still finding the server)
    second = ActionClient(rig.node, FollowJointTrajectory, "/controller/follow_joint_trajectory")
    assert second.wait_for_server(timeout_sec=10)
    n0 = len(rig.status)
    f1 = moveit.send_goal_async(_dense_goal(t, q, qd, qdd))
    rig.wait(lambda: f1.done(), 10, "the fast goal's answer")
    r1 = f1.result().get_result_async()
    rig.wait(lambda: any(s.startswith("TRACKING") for s in rig.status[n0:]), 10, "the fast goal running")
    k0 = len(seen)
    rig.wait(lambda: len(seen) > k0 and np.abs(seen[-1].reference.velocities).max() > 5.0, 20,
             "the reference moving fast")
    q_seen = np.array(seen[-1].reference.positions)
    target = q[-1]                                       # the line's end, reached later than the line would
    goal = _goal([q_seen, target], dt=0.5) if first_point == "as_seen" else _goal([target], dt=0.5)
    if first_point == "none":
        goal.trajectory.points[0].time_from_start = Duration(sec=0, nanosec=500_000_000)
    _h2, res2 = _send(rig, second, goal)
    rig.wait(lambda: r1.done(), 10, "the fast goal's result")
    assert res2.status == 4 and res2.result.error_code == R.SUCCESSFUL, res2.result.error_string
    assert r1.result().status == 6 and r1.result().result.error_string == "Current goal preempted by new incoming action."
    assert not any(s.startswith(("FAULT", "STOPPING")) for s in rig.status[n0:]), rig.status[n0:]


def test_oversized_goals_and_effort_fields_are_rejected_before_they_are_read(rig, moveit):
    """JTC's goal callback: a goal over max_points (2000; 50 000 here) or max_duration, or with a
    point's effort field (a torque is the controller's to choose), is rejected: not accepted, and
    the controller never hears of it (its counts do not move)."""
    import time
    q0 = _home_q()
    diag0 = dict(rig.diag.get("delta_control: controller", {}))
    big = _goal([q0] * 50_000, dt=0.001)
    t0 = time.monotonic()
    fut = moveit.send_goal_async(big)
    rig.wait(lambda: fut.done(), 30, "the answer to a 50 000-point goal")
    assert not fut.result().accepted
    took = time.monotonic() - t0
    long = _goal([q0, q0], dt=61.0)                      # max_duration 60 s
    effort = _goal([q0, q0 + 0.01])
    effort.trajectory.points[1].effort = [1.0, 0.0, 0.0]
    for g in (long, effort):
        f = moveit.send_goal_async(g)
        rig.wait(lambda: f.done(), 10, "the answer")
        assert not f.result().accepted
    log = rig.procs[0].log()
    assert "50000 points exceed max_points 2000 (not read)" in log and "exceeds max_duration 60 s" in log
    assert "Trajectories with effort fields are currently not supported." in log
    rig.wait_new_diagnostics("delta_control: controller")
    diag1 = rig.diag["delta_control: controller"]
    for k in ("trajectories_accepted", "trajectories_rejected"):
        assert diag1[k] == diag0.get(k, diag1[k]), k
    assert rig.status[-1].startswith("HOLD")
    print(f"50 000-point goal rejected after {took:.2f} s")


def test_query_state_answers_the_reference_during_a_goal_and_the_held_point_after(rig, moveit):
    from builtin_interfaces.msg import Time
    from control_msgs.srv import QueryTrajectoryState
    q0 = _home_q()
    q1 = q0 + np.array([0.1, -0.05, 0.05])
    fut = moveit.send_goal_async(_goal([q0, q1], dt=2.0))
    rig.wait(lambda: fut.done(), 10, "the goal's answer")
    res = fut.result().get_result_async()
    rig.wait(lambda: any(s.startswith("TRACKING") for s in rig.status), 10, "tracking")
    r = rig.call(QueryTrajectoryState, "/controller/query_state", QueryTrajectoryState.Request())   # time 0: now
    assert r.success and list(r.name) == NAMES and len(r.position) == len(r.velocity) == len(r.acceleration) == 3
    assert "from its start" in r.message, r.message
    assert np.all(np.minimum(q0, q1) - 1e-6 <= r.position) and np.all(np.array(r.position) <= np.maximum(q0, q1) + 1e-6)
    far = rig.call(QueryTrajectoryState, "/controller/query_state", QueryTrajectoryState.Request(time=Time(sec=100000)))
    assert far.success and "its last point" in far.message and np.allclose(far.position, q1, atol=1e-9), far.message
    early = rig.call(QueryTrajectoryState, "/controller/query_state", QueryTrajectoryState.Request(time=Time(nanosec=1)))
    assert not early.success and "before the running trajectory's start" in early.message, early.message
    rig.wait(lambda: res.done(), 60, "the goal's result")
    held = rig.call(QueryTrajectoryState, "/controller/query_state", QueryTrajectoryState.Request())
    assert held.success and "held position" in held.message and np.allclose(held.position, q1, atol=1e-9)
    assert held.velocity.tolist() == [0.0] * 3


def test_a_short_goal_that_misses_its_goal_ends_inside_moveits_execution_window(rig, moveit):
    """MoveIt cancels an execution 1.1 x its duration + 0.5 s after sending it (its defaults, the
    controller's action.* parameters).  A 0.2 s goal whose goal tolerance cannot be met (1e-9 rad)
    ends GOAL_TOLERANCE_VIOLATED before that, in sim time (the controller's clock)."""
    from rosgraph_msgs.msg import Clock
    clock = []
    rig.node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec + m.clock.nanosec * 1e-9), 10)
    rig.wait(lambda: clock, 10, "/clock")
    q0 = _home_q()
    tight = [JointTolerance(name=n, position=1e-9) for n in NAMES]
    t_sent = clock[-1]
    _h, r = _send(rig, moveit, _goal([q0, q0 + np.array([0.02, 0.0, 0.0])], dt=0.2, goal_tolerance=tight))
    t_result = clock[-1]
    assert r.status == 6 and r.result.error_code == R.GOAL_TOLERANCE_VIOLATED, r.result.error_string
    assert "goal_time_tolerance 0.3" in r.result.error_string, r.result.error_string     # cut from 0.5 s
    assert t_result - t_sent <= 1.1 * 0.2 + 0.5, (t_result - t_sent)
