"""The user's workflow: record bags (round trip at 5 kHz, SIGKILL), publish trajectories from the
command line, colcon build, and one short end-to-end demo in lockstep mode."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from delta_control.tools.launch import ros_env

PY = sys.executable
REPO = Path(__file__).resolve().parents[1]


def pump(rig, seconds, n_per_topic_rate=5000):
    """Publish JointState + Float64MultiArray at 5 kHz from a deadline thread; return the count."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from delta_control.ros.plumbing.qos import HOT_PUB
    from delta_control.control.rt_loop import DeadlineLoop
    p1 = rig.node.create_publisher(JointState, "/delta/servo/joint_feedback", HOT_PUB)
    p2 = rig.node.create_publisher(Float64MultiArray, "/delta/servo/effort_command", HOT_PUB)
    rig.wait(lambda: p1.get_subscription_count() and p2.get_subscription_count(), 15, "the recorder")
    time.sleep(0.5)
    m = JointState(name=["a", "b", "c"], position=[0.0, 0.0, 0.0])
    c = Float64MultiArray(data=[1.0, 2.0, 3.0])
    n = [0]

    def work(_t):
        m.position = [float(n[0]), 0.0, 0.0]
        p1.publish(m)
        p2.publish(c)
        n[0] += 1
    loop = DeadlineLoop(1.0 / n_per_topic_rate, work).start()
    time.sleep(seconds)
    loop.stop()
    time.sleep(0.5)
    return n[0]


def recorder(rig, out, extra=()):
    cmd = [PY, "-m", "delta_control.tools.bag_recorder", "-o", str(out), "--topics", "/delta/servo/joint_feedback",
           "/delta/servo/effort_command", *extra]
    return subprocess.Popen(cmd, env=rig.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def read_positions(bag):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic == "/delta/servo/joint_feedback"]
        return [r.deserialize(raw, c.msgtype).position[0] for c, _, raw in r.messages(connections=conns)], \
            {c.topic: c.msgcount for c in r.connections}


def test_recorder_round_trip_at_5khz(rig, tmp_path):
    bag = tmp_path / "bag"
    rec = recorder(rig, bag)
    sent = pump(rig, 3.0)
    rec.send_signal(signal.SIGINT)
    out = rec.communicate(timeout=30)[0]
    assert rec.returncode == 0, out
    pos, counts = read_positions(bag)
    # contents: the sequence numbers come back in order, nothing duplicated
    assert pos == sorted(pos) and len(set(pos)) == len(pos)
    assert counts["/delta/servo/joint_feedback"] == counts["/delta/servo/effort_command"] == len(pos)
    assert len(pos) >= 0.99 * sent, f"recorded {len(pos)} of {sent}"
    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta and "RIHS01_" in meta
    assert "reliability: reliable" in meta


def test_recorder_killed_with_sigkill_loses_at_most_one_second(rig, tmp_path):
    bag = tmp_path / "bag"
    rec = recorder(rig, bag)
    sent = pump(rig, 4.0)
    rec.kill()
    rec.wait()
    assert not (bag / "metadata.yaml").exists()        # no clean close happened
    r = subprocess.run([PY, "-m", "delta_control.tools.bag_recorder", "--recover", str(bag)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    pos, _ = read_positions(tmp_path / "bag_recovered")
    assert len(pos) >= sent - 5000, f"recovered {len(pos)} of {sent} at 5 kHz: lost more than 1 s"
    assert len(pos) > 0.5 * sent and pos == sorted(pos)   # (the former SIGKILL test's bounds)


def test_a_full_disk_leaves_a_readable_bag_with_the_true_count(rig, tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], check=True)
    try:
        bag = mnt / "bag"
        rec = recorder(rig, bag)
        pump(rig, 6.0)                                  # ~1.5 MB/s: the 3 MiB disk fills
        out = rec.communicate(timeout=60)[0]
        assert rec.returncode == 1 and "ERROR while writing" in out, out
        pos, counts = read_positions(bag)               # readable, with its metadata.yaml
        claimed = int(out.split("messages in the bag")[0].rsplit(" ", 2)[-2])
        assert claimed == sum(counts.values()) and counts["/delta/servo/joint_feedback"] == len(pos) > 0, out
        assert pos == sorted(pos)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_recorder_refuses_an_unwritable_or_existing_path(rig, tmp_path):
    for out, why in ((tmp_path / "missing_dir" / "bag", "does not exist"), (tmp_path, "exists")):
        r = subprocess.run([PY, "-m", "delta_control.tools.bag_recorder", "-o", str(out), "--duration", "1"],
                           env=rig.env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and why in r.stderr, r.stderr


def test_trajectory_publisher_validates_before_publishing():
    ok = subprocess.run([PY, "-m", "delta_control.tools.trajectory_publisher", "--dry-run", "line", "--axis", "y"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "joint 1 torque" in ok.stdout and "7.000 m/s" in ok.stdout
    bad = subprocess.run([PY, "-m", "delta_control.tools.trajectory_publisher", "--dry-run", "line", "--center", "0", "0",
                          "0.5"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 3 and "REJECTED" in bad.stderr and "not usable" in bad.stderr


def test_trajectory_publisher_options_go_before_or_after_the_kind():
    """README's `trajectory_publisher line --axis x --wait` once failed: options worked only before
    the subcommand.  After it they override what came before it."""
    def run(*args):
        return subprocess.run([PY, "-m", "delta_control.tools.trajectory_publisher", *args],
                              capture_output=True, text=True, timeout=60)
    after = run("line", "--axis", "x", "--dry-run", "--rate", "500")
    before = run("--rate", "500", "--dry-run", "line", "--axis", "x")
    both = run("--rate", "1000", "line", "--rate", "500", "--dry-run")
    for r in (after, before, both):
        assert r.returncode == 0 and "dry run" in r.stdout, r.stderr
    assert "74 points" in after.stdout and after.stdout == before.stdout == both.stdout, after.stdout


@pytest.mark.parametrize("module,node", [("controller.node", "controller"), ("servo.node", "mujoco_servo")])
def test_node_help_prints_usage_and_exits_0_and_stray_arguments_exit_2(module, node):
    """`controller --help` used to start the node."""
    h = subprocess.run([PY, "-m", f"delta_control.ros.{module}", "--help"], capture_output=True, text=True, timeout=60)
    assert h.returncode == 0 and f"ros2 run delta_control {node}" in h.stdout and "--ros-args" in h.stdout, h
    bad = subprocess.run([PY, "-m", f"delta_control.ros.{module}", "--bogus"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "--bogus" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_colcon_build_installs_the_executables(tmp_path):
    colcon = Path(PY).parent / "colcon"
    r = subprocess.run([str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO),
                        "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    lib = tmp_path / "install" / "delta_control" / "lib" / "delta_control"
    for exe in ("controller", "mujoco_servo", "trajectory_publisher", "bag_recorder", "delta-control"):
        assert (lib / exe).is_file(), f"{exe} missing in {sorted(p.name for p in lib.iterdir())}"
    share = tmp_path / "install" / "delta_control" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "delta_control").is_file()
    assert (share / "delta_control" / "config" / "delta.yaml").is_file()
    # the installed executable runs from the install tree and finds its packaged config
    site = next((tmp_path / "install" / "delta_control" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site))
    r = subprocess.run([str(lib / "delta-control"), "mjcf", "--variant", "simplified"], capture_output=True,
                       text=True, env=env, timeout=60, cwd=tmp_path)
    assert r.returncode == 0 and "<mujoco" in r.stdout, r.stderr


def test_demo_end_to_end_in_lockstep(tmp_path):
    env = ros_env(190 + os.getpid() % 9)
    r = subprocess.run([PY, "-m", "delta_control.tools.cli", "demo", "--mode", "lockstep", "--quick", "--cycles", "1",
                        "--out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    labels = [g["label"] for g in s["segments"]]
    assert "line x, 7 m/s" in labels and "pick-and-place x1" in labels
    line = next(g for g in s["segments"] if g["label"] == "line x, 7 m/s")
    assert line["rms_tracking_error_mm"] < 0.5 and line["ended"] == "HOLD"
    assert s["trajectory_results"] == {"line x, 7 m/s": "SUCCESSFUL", "pick-and-place x1": "SUCCESSFUL"}, s
    assert "| line x, 7 m/s |" in (tmp_path / "summary.md").read_text()
    assert s["bag_messages_recorded"] >= 0.99 * s["bag_messages_published"] > 1000
    for k in ("rms_tracking_error_mm", "max_tracking_error_mm", "pid_rate_hz", "ff_rate_hz",
              "pid_ticks_within_50us_pct", "bag_messages_published", "bag_messages_recorded"):
        assert k in s
    for png in ("path_3d.png", "tracking_error.png", "torques.png", "loop_timing.png"):
        assert (tmp_path / png).stat().st_size > 10000
    # every period in /delta/servo/samples, read by an independent reader (mcap-ros2, not rosbags)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as f:
        rows = [np.asarray(m.data).reshape(m.layout.dim[0].size, m.layout.dim[1].size) for _s, _c, _m, m in
                make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/delta/servo/samples"])]
    a = np.vstack(rows)
    assert np.all(np.diff(np.round(a[:, 0] / 2e-4)) == 1) and len(a) == s["samples_periods_recorded"] > 5000
    assert s["samples_gaps"] == 0 and s["samples_periods_recorded"] == s["samples_periods_published"]


def test_markers_draw_the_closed_chain_from_fk():
    from visualization_msgs.msg import Marker
    from delta_control.ros.controller.markers import robot_markers
    from delta_control.model.robot import DeltaRobot
    R = DeltaRobot()
    p = np.array([0.05, -0.03, 0.35])
    arr = robot_markers(R.params, R.inverse_kinematics(p), desired_path=[p, p + 0.01], actual_path=[p, p])
    by_id = {m.id: m for m in arr.markers}
    arms, rods, plat = by_id[1], by_id[2], by_id[3]
    assert arms.type == Marker.LINE_LIST and len(arms.points) == 6 and len(rods.points) == 12
    assert np.allclose([plat.pose.position.x, plat.pose.position.y, plat.pose.position.z], p)
    # every rod of every parallelogram has the link-2 length: the chain is closed
    pts = np.array([[q.x, q.y, q.z] for q in rods.points]).reshape(-1, 2, 3)
    assert np.allclose(np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1), R.params.l2, atol=1e-9)


def test_demo_interrupted_stops_everything_and_still_closes_the_bag(tmp_path):
    env = ros_env(180 + os.getpid() % 9)
    p = subprocess.Popen([PY, "-m", "delta_control.tools.cli", "demo", "--mode", "lockstep", "--out", str(tmp_path)],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = ""
    t_end = time.monotonic() + 120
    while "moving to its start" not in seen and time.monotonic() < t_end:
        line = p.stdout.readline()
        if not line:
            break
        seen += line
    assert "moving to its start" in seen, seen
    p.send_signal(signal.SIGINT)                      # Ctrl-C
    rest = p.communicate(timeout=120)[0]
    assert p.returncode == 130, seen + rest
    assert (tmp_path / "bag" / "metadata.yaml").is_file()       # the recorder closed the bag
    assert "closed" in (tmp_path / "logs" / "bag_recorder.log").read_text()
    log = (tmp_path / "logs" / "bringup.log").read_text()      # both nodes in one process (the default)
    assert "[controller]: stopped in" in log and "[mujoco_servo]: stopped:" in log    # clean shutdowns, no kills


@pytest.mark.parametrize("value,why", [("50,40", "three integers"), ("50,x,30", "three integers"),
                                       ("30,40,20", "the servo's must be the highest"),
                                       ("99,40,30", "three integers")])
def test_demo_refuses_bad_thread_priorities_before_starting_anything(tmp_path, value, why):
    r = subprocess.run([PY, "-m", "delta_control.tools.cli", "demo", "--thread-priorities", value, "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--thread-priorities" in r.stderr and why in r.stderr, r.stderr
    assert not (tmp_path / "logs").exists()


def _entry_points():
    import re as _re
    text = (REPO / "setup.py").read_text()
    return _re.findall(r'"([\w-]+) = (delta_control[\w.]+):main"', text)


_SUBCOMMANDS = ["validate", "mjcf", "params", "lifecycle", "param", "trajectory", "record", "report", "demo"]


@pytest.mark.parametrize("argv", [[m] for _n, m in _entry_points()] +
                         [["delta_control.tools.cli", sub] for sub in _SUBCOMMANDS])
def test_help_on_every_executable_prints_usage_and_starts_nothing(argv):
    """Every console script of setup.py and every delta-control subcommand: --help prints usage,
    exits 0, within seconds, without a node (no ROS graph needed: no domain is set up here)."""
    r = subprocess.run([PY, "-m", *argv, "--help"], capture_output=True, text=True, timeout=30,
                       env=dict(os.environ, ROS_DOMAIN_ID="231", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    assert r.returncode == 0 and "usage" in r.stdout.lower() and "Traceback" not in r.stderr, r.stderr[-1000:]


@pytest.mark.parametrize("argv", [["delta_control.tools.cli", "validate"], ["delta_control.tools.cli", "mjcf"],
                                  ["delta_control.tools.trajectory_publisher", "line", "--dry-run"],
                                  ["delta_control.ros.controller.node", "--ros-args"],
                                  ["delta_control.ros.servo.node", "--ros-args"]])
@pytest.mark.parametrize("bad", ["missing", "malformed"])
def test_a_missing_or_malformed_parameter_file_is_one_line_and_exit_2(argv, bad, tmp_path):
    path = tmp_path / "robot.yaml"
    if bad == "malformed":
        path.write_text("robot: [unclosed\n")
    r = subprocess.run([PY, "-m", *argv, "--params-file", str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert str(path) in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_trajectory_publisher_prints_the_planned_peak_acceleration_and_what_interpolation_makes_of_it():
    """`line --axis x` (amax 100 m/s^2) at 1000 points per second once printed 'peak accel 136.00'."""
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.trajectory_publisher", "line", "--axis", "x",
                        "--dry-run"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if "peak accel" in x)
    assert "100.00 m/s^2 planned" in line and "1000 Hz points" in line, line
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.trajectory_publisher", "line", "--axis", "x",
                        "--dry-run", "--rate", "5000"], capture_output=True, text=True, timeout=60)
    line = next(x for x in r.stdout.splitlines() if "peak accel" in x)
    assert line.strip() == "peak accel      100.00 m/s^2 planned", line
