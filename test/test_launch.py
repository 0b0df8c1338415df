"""The launch file run the way users run it: `ros2 launch delta_control delta_control.launch.py`
by the real launch 3.4.3 and launch_ros 0.26.6 (test/run_launch.py is what ros2launch calls) on a
`colcon build` install space.  With its defaults and two processes, one robot comes up active in
HOLD, tracks the 7 m/s line and Ctrl-C ends everything cleanly; two robots in namespaces share a
domain, each on its own trajectory, each recorded into its own bag that holds it alone."""
import math
import signal
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("launch_ros.actions", reason="launch_ros does not import here: make test installs it from "
                    "../shared/vendor (interfaces/vendor_launch.py); a full ROS install has it")

from rosutil import REPO, Launch, run_tool  # noqa: E402


def _statuses(rig, ns=""):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String
    got = []
    rig.node.create_subscription(String, f"{ns}/controller/status", lambda m: got.append(m.data),
                                 QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return got


def _starved(status) -> bool:
    """The controller faulted (on this host: a stall of more than feedback_timeout, seen as stale
    feedback, or a target that arrived while it was in that FAULT)."""
    return any(x.startswith("FAULT") for x in status)


def _hold(rig, status, launch, timeout=60):
    rig.wait(lambda: any(s.startswith("HOLD") for s in status) or not launch.alive(), timeout,
             "the controller in HOLD")
    assert launch.alive(), launch.log()[-3000:]


def _ctrl_c(launch):
    """Ctrl-C as a terminal gives it: launch asks every process to stop.  Every process ends on
    that first SIGINT (launch escalates to SIGTERM after 5 s: it must not have to)."""
    code = launch.stop(signal.SIGINT, timeout=30)
    log = launch.log()
    assert code == 0, log[-3000:]
    assert "Traceback" not in log and "sending signal 'SIGTERM'" not in log, log[-3000:]
    assert "process has finished cleanly" in log and "exit code" not in log.split("sending signal 'SIGINT'")[-1], \
        log[-3000:]
    return log


@pytest.mark.parametrize("composed", [True, False])
def test_the_launch_file_brings_the_robot_up_tracks_the_line_and_ctrl_c_ends_it(rig, workspace, composed):
    status = _statuses(rig)
    launch = Launch(rig, workspace, "launch", **({} if composed else {"composed": False}))
    _hold(rig, status, launch)
    for attempt in range(3):
        # HOLD is said from inside the controller's activate: its lifecycle reads active once that returns
        t_end = time.monotonic() + 15.0
        while (states := (rig.lifecycle_state("controller"), rig.lifecycle_state("mujoco_servo"))) != ("active", "active"):
            if _starved(status) and states[0] == "inactive" and attempt < 2:
                break
            assert time.monotonic() < t_end, f"controller, mujoco_servo: {states} 15 s after HOLD\n{launch.log()[-3000:]}"
            time.sleep(0.2)
        else:
            r = run_tool(rig, workspace, "trajectory_publisher", "line", "--axis", "x", "--wait")
            faulted = _starved(status) or "controller: FAULT" in r.stdout      # (its status may lag the tool's)
            if r.returncode == 0 or not (faulted and attempt < 2):
                break
        # two realtime processes and this test on 2 shared cores: a host stall of more than
        # feedback_timeout is a stale-feedback FAULT, the controller leaves active (its job), and a
        # line sent meanwhile is rejected; an operator activates it again, and so does this test
        # (at most twice)
        rig.wait(lambda: rig.lifecycle_state("controller") == "inactive", 10, "the faulted controller inactive")
        status.clear()
        assert rig.transition("controller", "activate"), launch.log()[-3000:]
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]          # exit 0: SUCCESSFUL
    log = _ctrl_c(launch)
    assert "exit: drives off" in log, log[-2000:]


def test_ctrl_c_during_start_up_ends_every_process_cleanly(rig, workspace):
    launch = Launch(rig, workspace, "launch_early")
    time.sleep(1.5)                       # the nodes are being built, configured, activated
    _ctrl_c(launch)


def _bag(path):
    """(topic -> count, messages by topic) of a bag, read with rosbags (not the recorder)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    msgs = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            if conn.msgtype.startswith("control_msgs"):
                continue                   # (a type rosbags does not ship; counted below)
            msgs.setdefault(conn.topic, []).append(r.deserialize(raw, conn.msgtype))
        counts = {c.topic: c.msgcount for c in r.connections}
    return counts, msgs


def test_two_robots_in_namespaces_share_a_domain_each_tracking_its_own_line_into_its_own_bag(rig, workspace,
                                                                                          tmp_path):
    import mujoco
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String
    (tmp_path / "bag1").mkdir()                       # an existing directory: the launch picks bag1_2
    robots = {}
    for n, axis in ((1, "x"), (2, "y")):
        ns = f"/robot{n}"
        robots[n] = (ns, axis, _statuses(rig, ns),
                     Launch(rig, workspace, f"robot{n}", namespace=f"robot{n}", record=True, bag=tmp_path / f"bag{n}"))
    for ns, _axis, status, launch in robots.values():
        _hold(rig, status, launch, timeout=90)
        # a recorder sees a subscription in the graph before the publisher has matched it (on this
        # host once after the line had run: robot1's bag held no motion); a topic it has taken a
        # message of has matched both ways
        for topic in (f"{ns}/controller/platform", f"{ns}/delta/servo/samples"):
            rig.wait(lambda: f"receiving {topic}\n" in launch.log(), 30, f"{ns}'s recorder receiving {topic}")
    # both lines at once, each to its own robot
    import subprocess
    from rosutil import install_env
    pubs = [subprocess.Popen(["trajectory_publisher", "line", "--axis", axis, "--wait", "--ros-args", "-r",
                              f"__ns:={ns}"], env=install_env(workspace, rig.domain), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True) for ns, axis, _s, _l in robots.values()]
    outs = [p.communicate(timeout=180)[0] for p in pubs]
    assert [p.returncode for p in pubs] == [0, 0], outs
    # every topic of the package is under its robot's namespace; shared: only ROS's own and /tf, /diagnostics
    topics = {t for t, _ in rig.node.get_topic_names_and_types()}
    shared = {t for t in topics if not t.startswith(("/robot1/", "/robot2/"))}
    assert shared <= {"/tf", "/tf_static", "/diagnostics", "/rosout", "/parameter_events", "/controller/status"}, shared
    for n in (1, 2):
        assert {f"/robot{n}/joint_states", f"/robot{n}/clock", f"/robot{n}/delta/servo/samples",
                f"/robot{n}/robot_description", f"/robot{n}/controller/follow_joint_trajectory/_action/status"} <= topics
    # robot1's robot_description loads in MuJoCo with the three actuated joints
    desc = []
    rig.node.create_subscription(String, "/robot1/robot_description", lambda m: desc.append(m.data),
                                 QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    rig.wait(lambda: desc, 10, "robot1/robot_description")
    model = mujoco.MjModel.from_xml_string(desc[0])
    assert {"joint_1", "joint_2", "joint_3"} <= {model.joint(i).name for i in range(model.njnt)}
    # with the joint angles robot1 publishes (every joint), MuJoCo puts each forearm's end on the platform
    from sensor_msgs.msg import JointState
    full = []
    rig.node.create_subscription(JointState, "/robot1/joint_states", lambda m: len(m.name) > 3 and full.append(m), 10)
    rig.wait(lambda: full, 10, "robot1's joint_states with every joint")
    data = mujoco.MjData(model)
    for name, q in zip(full[-1].name, full[-1].position):
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = q
    mujoco.mj_kinematics(model, data)
    from delta_control.model.params import DeltaParams
    P = DeltaParams.default()
    mount = data.body("platform_mount_1")
    centre = mount.xpos + mount.xmat.reshape(3, 3) @ np.array([-P.b, 0.0, 0.0])
    for i, phi in enumerate(P.phi):
        fa = data.body(f"forearm_{i + 1}")
        end = fa.xpos + fa.xmat.reshape(3, 3) @ np.array([P.l2, 0.0, 0.0])
        attach = centre + np.diag([1.0, -1.0, -1.0]) @ (P.b * np.array([math.cos(phi), math.sin(phi), 0.0]))
        assert np.linalg.norm(end - attach) < 1e-4, (i, end, attach)
    for _ns, _axis, _status, launch in robots.values():
        _ctrl_c(launch)
    assert (tmp_path / "bag1_2" / "metadata.yaml").is_file() and not any((tmp_path / "bag1").iterdir())
    for n, bag in ((1, tmp_path / "bag1_2"), (2, tmp_path / "bag2")):
        counts, msgs = _bag(bag)
        other = f"/robot{3 - n}/"
        assert not [t for t in counts if t.startswith(other)], counts
        assert counts[f"/robot{n}/delta/servo/samples"] > 100 and counts[f"/robot{n}/controller/state"] > 0
        frames = {t.child_frame_id for m in msgs["/tf"] for t in m.transforms}
        assert frames and all(f.startswith(f"robot{n}/") for f in frames), frames
        names = {s.name for m in msgs["/diagnostics"] for s in m.status}
        assert names and all(s.startswith(f"robot{n}/delta_control: ") for s in names), names
        # what the bag's robot did: its own line (x for robot1, y for robot2), nothing of the other's
        p = np.array([[m.point.x, m.point.y] for m in msgs[f"/robot{n}/controller/platform"]])
        moved = p.max(axis=0) - p.min(axis=0)
        assert moved[n - 1] > 0.5 and moved[2 - n] < 0.01, moved
        result = [dict((kv.key, kv.value) for kv in m.values).get("result") for m in msgs[f"/robot{n}/controller/state"]]
        assert "SUCCESSFUL" in result, result


def test_the_rviz_config_shows_the_robot_model_and_the_markers():
    cfg = yaml.safe_load((REPO / "rviz" / "delta_control.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "base_link"            # z up: the robot stands upright
    by_class = {d["Class"]: d for d in vm["Displays"]}
    model = by_class["rviz_default_plugins/RobotModel"]
    assert model["Description Source"] == "Topic" and model["Description Topic"]["Value"] == "robot_description"
    assert model["Description Topic"]["Durability Policy"] == "Transient Local"
    assert by_class["rviz_default_plugins/MarkerArray"]["Topic"]["Value"] == "controller/markers"
    from delta_control.model import description
    from delta_control.model.params import DeltaParams
    assert "base_link" in description.robot_tree(DeltaParams.default()).links


def test_the_full_install_steps_install_only_what_a_ros_install_lacks():
    """README's full-install block pip-installs requirements-base.txt: nothing ROS ships (no
    ros-jazzy-* wheels beside /opt/ros), and together with requirements-ros.txt it is the venv's
    whole requirements.txt."""
    readme = (REPO / "README.md").read_text()
    assert "pip install -r src/delta_control/requirements-base.txt" in readme
    base = [l for l in (REPO / "requirements-base.txt").read_text().splitlines() if l and not l.startswith("#")]
    assert base and not any(l.startswith(("ros-", "numpy", "PyYAML", "colcon")) for l in base), base
    req = (REPO / "requirements.txt").read_text()
    assert "-r requirements-ros.txt" in req and "-r requirements-base.txt" in req
