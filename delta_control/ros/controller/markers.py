"""The robot as visualization_msgs/MarkerArray, from our own FK: URDF cannot express the closed
chain, so markers computed from the model are the honest picture (RViz / Foxglove, live or from
a bag).  Pure function of the joint angles and paths; the controller node publishes it."""
from __future__ import annotations

import numpy as np

from ..plumbing.msgs import sec_nsec
from ...model import kinematics as kin
from ...model.params import DeltaParams


def robot_markers(P: DeltaParams, theta, desired_path=None, actual_path=None, frame: str = "delta_base", stamp=None):
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray
    th = np.asarray(theta, dtype=float)
    p, ok = kin.forward_kinematics(P, th[None])
    p = p[0]
    c, s = np.cos(P.phi), np.sin(P.phi)
    A = np.stack([P.a * c, P.a * s, np.zeros(3)], 1)
    M = kin.elbow_points(P, th[None])[0]
    B = p + P.b * np.stack([c, s, np.zeros(3)], 1)
    arr = MarkerArray()

    def mk(mid, typ, rgba, scale, pts=None, pose=None):
        m = Marker()
        m.header.frame_id = frame
        if stamp is not None:
            m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = "delta", mid, typ, Marker.ADD
        m.color.r, m.color.g, m.color.b, m.color.a = rgba
        m.scale.x, m.scale.y, m.scale.z = scale
        m.pose.orientation.w = 1.0
        if pose is not None:
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(x) for x in pose)
        if pts is not None:
            m.points = [Point(x=float(q[0]), y=float(q[1]), z=float(q[2])) for q in pts]
        return m
    arr.markers.append(mk(0, Marker.CYLINDER, (0.3, 0.3, 0.3, 1.0), (2 * (P.a + 0.03), 2 * (P.a + 0.03), 0.02), pose=(0, 0, -0.012)))
    arr.markers.append(mk(1, Marker.LINE_LIST, (0.9, 0.45, 0.1, 1.0), (0.02, 0, 0), pts=[x for i in range(3) for x in (A[i], M[i])]))
    # the parallelograms: two rods per leg, offset along the hinge axis
    w = 0.03
    rods = []
    for i in range(3):
        y = np.array([-s[i], c[i], 0.0]) * w
        rods += [M[i] + y, B[i] + y, M[i] - y, B[i] - y]
    arr.markers.append(mk(2, Marker.LINE_LIST, (0.65, 0.65, 0.75, 1.0), (0.008, 0, 0), pts=rods))
    arr.markers.append(mk(3, Marker.CYLINDER, (0.2, 0.6, 0.9, 1.0), (2 * (P.b + 0.01), 2 * (P.b + 0.01), 0.008), pose=p))
    if desired_path is not None and len(desired_path) > 1:
        arr.markers.append(mk(4, Marker.LINE_STRIP, (0.1, 0.8, 0.1, 0.8), (0.003, 0, 0), pts=desired_path))
    if actual_path is not None and len(actual_path) > 1:
        arr.markers.append(mk(5, Marker.LINE_STRIP, (0.9, 0.1, 0.1, 0.8), (0.003, 0, 0), pts=actual_path))
    return arr


class MarkerPublisher:
    """~/markers at marker_rate while the node is active and someone listens: the arms, the
    measured trail (last 100 points) and the desired path; from the loop's latest sample and
    snapshot (executor thread)."""

    def __init__(self, node, loop, rate: float, frame: str):
        import collections
        import time

        from visualization_msgs.msg import MarkerArray

        from ..plumbing.rclpy_tools import steady_timer
        self.loop, self.frame, self._time = loop, frame, time
        self.pub = node.create_lifecycle_publisher(MarkerArray, "~/markers", 1)
        self._trail = collections.deque(maxlen=100)
        self._desired_sent = (None, 0.0)      # (reference, monotonic time) of the last desired path sent
        if rate > 0:
            steady_timer(node, 1.0 / rate, self.publish)

    def publish(self):
        from builtin_interfaces.msg import Time
        loop = self.loop
        latest, snap = loop.latest, loop.snap
        if latest is None or snap.state == "IDLE" or self.pub.get_subscription_count() == 0:
            return
        robot = snap.robot
        try:
            self._trail.append(robot.fast.fk(*latest.q))
            # building a MarkerArray costs ~0.1 ms per point here, with the GIL held: the desired
            # path (<= 100 points) goes out when it changes and every 2 s (RViz keeps it meanwhile)
            ref, now = snap.reference.ref, self._time.monotonic()
            desired = None
            if ref is not None and ref.p is not None and (ref is not self._desired_sent[0]
                                                          or now - self._desired_sent[1] > 2.0):
                desired = ref.p[:: max(1, ref.n // 100)]
                self._desired_sent = (ref, now)
            sec, nsec = sec_nsec(latest.now)
            self.pub.publish(robot_markers(robot.params, latest.q, desired, list(self._trail), self.frame,
                                           Time(sec=sec, nanosec=nsec)))
        except Exception as e:       # a pose FK cannot close: skip the frame, say why once
            loop.status.note(f"markers skipped: {e}")
