"""Publishing off the loop thread (ros/outbox.py) and without the GIL (wire.RawPublish)."""
import threading
import time

import rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from delta_control.ros.plumbing.outbox import Outbox
from delta_control.ros.plumbing.ffi import RawPublish


class FakePublisher:
    def __init__(self, fail=False):
        self.got, self.fail = [], fail

    def publish(self, msg):
        if self.fail:
            raise RuntimeError("destroyed")
        self.got.append(msg)


def test_the_outbox_publishes_everything_in_order_from_its_own_thread():
    a, b = FakePublisher(), FakePublisher()
    threads = set()
    a.publish = lambda m, _p=a.publish: (threads.add(threading.current_thread().name), _p(m))
    box = Outbox("test-outbox", period=0.001).start()
    for k in range(1000):
        box.put(a if k % 2 else b, k)
    time.sleep(0.05)
    box.stop()
    assert a.got == list(range(1, 1000, 2)) and b.got == list(range(0, 1000, 2))
    assert threads == {"test-outbox"} and box.published == 1000 and box.dropped == 0
    assert box.published_by[a] == 500


def test_a_full_outbox_drops_the_newest_and_counts_them_and_errors_are_counted_not_raised():
    p, bad = FakePublisher(), FakePublisher(fail=True)
    box = Outbox("test-outbox", capacity=10)             # not started: nothing leaves meanwhile
    for k in range(15):
        box.put(p, k)
    box.put(bad, "x")
    assert box.dropped == 6 and box.backlog == 10
    box.stop()                                          # what is left is published at the end
    assert p.got == list(range(10)) and box.errors == 0
    box.put(bad, "x")
    box.flush()
    assert box.errors == 1 and "destroyed" in box.last_error


def test_a_job_is_called_on_the_outbox_thread_and_its_messages_published_in_its_place_and_order():
    a, b = FakePublisher(), FakePublisher()
    where = []
    box = Outbox("test-outbox", period=0.001)

    def job():
        where.append(threading.current_thread().name)
        return [(a, "j1"), (b, "j2"), (a, "j3")]
    box.put(a, 0)
    box.put(None, job)
    box.put(a, 4)
    box.put(None, lambda: 1 / 0)                       # a failing job: counted, the rest go on
    box.put(b, 5)
    assert where == []                                  # nothing made on the loop thread
    box.start()
    time.sleep(0.05)
    box.stop()
    assert a.got == [0, "j1", "j3", 4] and b.got == ["j2", 5] and where == ["test-outbox"]
    assert box.published == 6 and box.errors == 1 and "ZeroDivisionError" in box.last_error


def test_raw_publish_delivers_the_same_bytes_as_rclpys_publish():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=211)
    try:
        node = rclpy.create_node("raw_publish_test", context=ctx)
        got = []
        node.create_subscription(JointState, "/raw_test", lambda m: got.append(m), 10)
        pub = node.create_publisher(JointState, "/raw_test", 10)
        m = JointState(name=["joint_1", "joint_2", "joint_3"], position=[1.5, -2.0, 3.25], velocity=[0.5, 0.0, -1.0],
                       effort=[10.0, -20.0, 30.0])
        m.header.stamp.sec, m.header.stamp.nanosec = 7, 250
        raw = RawPublish(pub)
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t_end = time.monotonic() + 10
        while len(got) < 3 and time.monotonic() < t_end:
            raw.publish(bytes(serialize_message(m)))
            ex.spin_once(timeout_sec=0.05)
        assert got, "nothing arrived"
        r = got[-1]
        assert list(r.name) == list(m.name) and list(r.position) == [1.5, -2.0, 3.25] and list(r.effort) == [10.0, -20.0, 30.0]
        assert (r.header.stamp.sec, r.header.stamp.nanosec) == (7, 250)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
