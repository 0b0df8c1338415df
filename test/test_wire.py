"""The byte layouts of the 5 kHz topics against rclpy's own serialization (random values), and
the point count read from a trajectory's bytes."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg, joint_trajectory_msg
from delta_control.ros.plumbing.wire import (F64_PADDING, JointStateLayout, StampedVector3Layout, decode_float64_array,
                                encode_float64_array, trajectory_point_count)

NAMES = ("joint_1", "joint_2", "joint_3")
rng = np.random.default_rng(7)


def test_effort_command_bytes_equal_rclpys_for_random_values():
    for _ in range(200):
        x = rng.normal(0, 30, 3).tolist()
        ref = serialize_message(Float64MultiArray(data=x))
        got = encode_float64_array(x)
        pad = F64_PADDING
        assert len(got) == len(ref) == 44
        assert got[:pad.start] == ref[:pad.start] and got[pad.stop:] == ref[pad.stop:]    # all but padding
        assert decode_float64_array(ref) == x == list(deserialize_message(got, Float64MultiArray).data)


def test_effort_commands_of_another_layout_decode_the_slow_way():
    from std_msgs.msg import MultiArrayDimension
    m = Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0])
    assert decode_float64_array(serialize_message(m)) == [1.0, 2.0, 3.0, 4.0]
    m = Float64MultiArray(data=[1.0, 2.0, 3.0])
    m.layout.dim = [MultiArrayDimension(label="joints", size=3, stride=3)]
    assert decode_float64_array(serialize_message(m)) == [1.0, 2.0, 3.0]


def _padding(lay) -> set:
    """The byte offsets of a layout that carry no meaning (CDR alignment)."""
    meaning = set()
    for a, z in lay._fixed:
        meaning |= set(range(a, z))
    for off in lay.offsets:
        meaning |= set(range(off, off + 24))
    meaning |= set(range(0, 12))                          # encapsulation + stamp
    return set(range(lay.size)) - meaning


def test_joint_feedback_bytes_equal_rclpys_for_random_values():
    lay = JointStateLayout(NAMES)
    for _ in range(200):
        sec, nsec = int(rng.integers(0, 2 ** 31)), int(rng.integers(0, 10 ** 9))
        q, v, e = (rng.normal(0, 2, 3).tolist() for _ in range(3))
        m = JointState(name=list(NAMES), position=q, velocity=v, effort=e)
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        ref = serialize_message(m)
        got = lay.encode(sec, nsec, q, v, e)
        # equal but for CDR alignment padding (rclpy leaves it uninitialised: it differs from one
        # serialization to the next) and the trailing bytes serialize_message may add
        pad = _padding(lay)
        assert len(got) <= len(ref) and all(got[i] == ref[i] for i in range(len(got)) if i not in pad)
        back = deserialize_message(got, JointState)
        assert list(back.position) == q and list(back.effort) == e
        t, q2, v2, e2 = lay.decode(ref)
        assert (q2, v2, e2) == (q, v, e) and t == pytest.approx(sec + nsec * 1e-9, abs=1e-9)


@pytest.mark.parametrize("kw", [dict(name=["a", "b", "c"]), dict(name=list(NAMES) + ["joint_4"]),
                                dict(name=list(NAMES), position=[0.0] * 2)])
def test_joint_feedback_of_another_layout_is_not_taken_for_ours(kw):
    m = JointState(**{"position": [0.0] * 3, "velocity": [0.0] * 3, "effort": [0.0] * 3, **kw})
    assert JointStateLayout(NAMES).decode(serialize_message(m)) is None


@pytest.mark.parametrize("frame", ["delta_base", "", "a_longer_frame_name_7"])
def test_1khz_point_and_vector_bytes_equal_rclpys_for_random_values(frame):
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    for typ, field in ((PointStamped, "point"), (Vector3Stamped, "vector")):
        lay = StampedVector3Layout(typ, frame)
        for _ in range(100):
            sec, nsec = int(rng.integers(0, 2 ** 31)), int(rng.integers(0, 10 ** 9))
            x, y, z = rng.normal(0, 1, 3).tolist()
            m = typ()
            m.header.frame_id = frame
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            v = getattr(m, field)
            v.x, v.y, v.z = x, y, z
            got = lay.encode(sec, nsec, x, y, z)
            assert got == serialize_message(m)
            back = getattr(deserialize_message(got, typ), field)
            assert (back.x, back.y, back.z) == (x, y, z)


def test_trajectory_point_count_is_read_from_the_bytes():
    for n in (0, 1, 7, 1000):
        t, p = np.arange(n) * 1e-3, np.zeros((n, 3))
        for m in (cartesian_trajectory_msg(t, p, frame_id="abcde"), joint_trajectory_msg(t, p, names=("j", "jo", "joi"))):
            assert trajectory_point_count(serialize_message(m)) == n
    with pytest.raises(ValueError):
        trajectory_point_count(b"\x00\x01\x00\x00\x01")


def test_joint_feedback_serialized_in_another_process_takes_the_fast_path():
    """rclpy leaves CDR padding uninitialised, so another process's bytes differ from ours in the
    padding: the decoder must read them all the same (each of several fresh processes)."""
    import subprocess
    import sys
    code = ("import sys; from rclpy.serialization import serialize_message; from sensor_msgs.msg import JointState\n"
            "m = JointState(name=['joint_1', 'joint_2', 'joint_3'], position=[1.5, -2.0, 3.25], velocity=[0.5, 0.0, -1.0],"
            " effort=[10.0, -20.0, 30.0]); m.header.stamp.sec, m.header.stamp.nanosec = 12, 345000000\n"
            "sys.stdout.write(bytes(serialize_message(m)).hex())")
    lay = JointStateLayout(NAMES)
    blobs = [bytes.fromhex(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                          check=True).stdout) for _ in range(4)]
    for data in blobs:
        d = lay.decode(data)
        assert d is not None
        t, q, v, e = d
        assert (q, v, e) == ([1.5, -2.0, 3.25], [0.5, 0.0, -1.0], [10.0, -20.0, 30.0]) and t == pytest.approx(12.345)
        # and a single changed character of a name is still another layout
        bad = bytearray(data)
        bad[data.index(b"joint_2") + 6] = ord("9")
        assert lay.decode(bytes(bad)) is None


def test_the_newest_drive_state_wins_across_its_two_readers():
    """Each sample of the servo's drive state comes twice (latched reader, best-effort reader):
    taken once, never after a newer one of the same sender (the latched reader replays what it
    held back, a late joiner's history too); a new sender starts its own count; a sample
    without a sequence is taken as it comes."""
    from delta_control.ros.plumbing.newest import NewestBySequence
    n = NewestBySequence()
    a, b = (b"servo-a", "fb-a"), (b"servo-a", "fb-b")      # (GID, feedback GID): a restarted servo is b
    assert n.take(a, "0") and n.take(a, "3")
    assert not n.take(a, "3")                    # the other reader's copy
    assert not n.take(a, "2") and not n.take(a, "0")     # held back by the latched reader: older
    assert n.take(a, "4")
    assert n.take(b, "0") and n.take(b, "1")     # another sender: its own count
    assert not n.take(a, "4")
    assert n.take(a, "") and n.take(a, "")       # no sequence (another publisher): as it comes


def test_a_sim_time_becomes_the_stamp_rclpy_makes_of_its_nanoseconds():
    """msgs.sec_nsec (every stamp the nodes write) against rclpy's Time.to_msg, ns by ns near whole
    seconds too."""
    import numpy as np
    from rclpy.time import Time

    from delta_control.ros.plumbing.msgs import sec_nsec
    ts = np.r_[np.random.default_rng(5).uniform(0, 1e4, 200), [0.0, 0.9999999996, 1.0000000004, 2.0 - 1e-10, 123.0002]]
    for t in ts:
        m = Time(nanoseconds=int(round(t * 1e9))).to_msg()
        assert sec_nsec(float(t)) == (m.sec, m.nanosec), t
