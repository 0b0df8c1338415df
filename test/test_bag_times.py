"""Bags timed as rosbag2 times them, on a system that ran before the recording: log time = when
the recorder received a message, publish time = when it was sent, a latched message at its
receipt; metadata.yaml's start and duration are the recording's.  The publishers run in another
process; the bag is read back with foxglove's mcap reader and rosbags (not the recorder's code)."""
import signal
import subprocess
import sys
import time

PY = sys.executable
PUBLISHER = r'''
import sys, time, rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import String
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("old_system")
latched = n.create_publisher(String, "/latched", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
fast = n.create_publisher(JointState, "/fast", 10)
latched.publish(String(data=str(time.time_ns())))          # sent once, long before the recording
print("latched sent", flush=True)
while rclpy.ok():
    fast.publish(JointState(name=["a"], position=[float(time.time_ns())]))
    time.sleep(0.01)
'''


def _mcap_times(bag):
    from mcap.reader import make_reader
    f = next(bag.glob("*.mcap"))
    out = {}
    with open(f, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time))
    return out


def test_a_bag_of_a_running_system_starts_with_the_recording_and_lasts_as_long(rig, tmp_path):
    pub = subprocess.Popen([PY, "-c", PUBLISHER], env=rig.env, stdout=subprocess.PIPE, text=True)
    try:
        assert pub.stdout.readline().startswith("latched sent")
        t_sent = time.time_ns()
        time.sleep(3.0)                                   # the system runs for 3 s before the recording
        bag = tmp_path / "bag"
        t_rec = time.time_ns()
        rec = subprocess.Popen([PY, "-m", "delta_control.tools.bag_recorder", "-o", str(bag), "--topics",
                                "/latched", "/fast", "/joint_states"], env=rig.env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        head = []                                         # its start-up (seen: > 3 s on a loaded host)
        while not (head and head[-1].startswith("[record] recording")):
            head.append(rec.stdout.readline())
            assert head[-1], "".join(head)                # (it ended before it recorded)
        t_ready = time.time_ns()
        time.sleep(3.0)
        rec.send_signal(signal.SIGINT)
        out = "".join(head) + rec.communicate(timeout=30)[0]
        t_end = time.time_ns()
        assert rec.returncode == 0, out
    finally:
        pub.send_signal(signal.SIGINT)
        pub.wait(10)
    times = _mcap_times(bag)
    # it says when a topic's first message is in (its publisher and it have matched both ways), and
    # only then: nobody publishes /joint_states here
    said = [ln.split()[-1] for ln in out.splitlines() if ln.startswith("[record] receiving ")]
    assert sorted(said) == ["/fast", "/latched"] and "/joint_states" not in times, out
    (latched_log, latched_pub), = times["/latched"]
    assert latched_pub <= t_sent + 5e8 and latched_pub < t_rec - 2e9        # sent 3 s before the recording
    assert t_rec <= latched_log <= t_end                                    # logged when the recorder got it
    fast = times["/fast"]
    assert len(fast) > 100
    assert all(t_rec <= log <= t_end and pub <= log + 1e6 and log - pub < 5e8 for log, pub in fast)
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:                                                  # metadata.yaml, read by rosbags
        start, duration = r.start_time, r.duration
    assert t_rec <= start <= t_ready + 1e9, (start - t_rec) / 1e9           # its first message (every 10 ms), not 3 s before
    assert start + duration <= t_end and duration > 1.0e9, duration / 1e9
    logs = [log for ts in times.values() for log, _ in ts]
    assert start == min(logs) and abs(start + duration - max(logs)) <= 1   # the recording's span (rosbags: +1 ns)


def test_qos_is_chosen_per_topic_as_rosbag2_chooses_it():
    from rclpy.qos import DurabilityPolicy as D, QoSProfile, ReliabilityPolicy as R
    from delta_control.tools.bag_recorder import rosbag2_qos

    def offer(r, d):
        return QoSProfile(depth=1, reliability=r, durability=d)
    q, warn = rosbag2_qos([offer(R.RELIABLE, D.TRANSIENT_LOCAL)] * 2)
    assert (q.reliability, q.durability, warn) == (R.RELIABLE, D.TRANSIENT_LOCAL, "")
    q, warn = rosbag2_qos([offer(R.RELIABLE, D.TRANSIENT_LOCAL), offer(R.BEST_EFFORT, D.VOLATILE)])
    assert (q.reliability, q.durability) == (R.BEST_EFFORT, D.VOLATILE)     # every publisher matches
    assert "best effort" in warn and "volatile" in warn
    q, warn = rosbag2_qos([])
    assert (q.reliability, q.durability) == (R.RELIABLE, D.VOLATILE)



def test_the_shipped_qos_overrides_hold_a_second_and_match_the_nodes_publishers():
    """config/qos_overrides.yaml (for `ros2 bag record --qos-profile-overrides-path`): rosbag2's
    keys only; each topic one the nodes publish, requested so that their publishers match
    (reliable and transient_local only where they offer it); at least 0.5 s of messages deep."""
    from pathlib import Path

    import yaml
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from delta_control.control.controller_params import DEFAULTS as C
    from delta_control.sim.servo_params import DEFAULTS as S
    from delta_control.tools.bag_recorder import DEFAULT_TOPICS, _known_qos
    over = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "qos_overrides.yaml").read_text())
    offers = _known_qos()
    rate = {"delta/servo/joint_feedback": S["rate"], "delta/servo/effort_command": S["rate"],
            "delta/servo/samples": S["in_process.samples_rate"]}
    assert {"/delta/servo/joint_feedback", "/delta/servo/effort_command", "/delta/servo/samples",
            "/delta/servo/drive_state", "/controller/status"} <= set(over)
    for topic, q in over.items():
        rel = topic.lstrip("/")
        assert rel in DEFAULT_TOPICS and set(q) <= {"history", "depth", "reliability", "durability"}, topic
        offer = offers[rel]
        if q["reliability"] == "reliable":
            assert offer.reliability == ReliabilityPolicy.RELIABLE, topic
        if q["durability"] == "transient_local":
            assert offer.durability == DurabilityPolicy.TRANSIENT_LOCAL, topic
        else:
            assert offer.durability == DurabilityPolicy.VOLATILE, topic      # (a latched topic recorded latched)
        hz = rate.get(rel, C["state_publish_rate"] if offer.durability == DurabilityPolicy.VOLATILE else 0)
        assert q["history"] == "keep_last" and q["depth"] >= 0.5 * hz, topic
