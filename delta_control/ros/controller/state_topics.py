"""The controller's state topics, made on the loop thread from byte templates and handed to its
outbox: ``joint_states``, ``~/reference`` (state_publish_rate, 100 Hz), ``~/platform``,
``~/platform_desired``, ``~/tracking_error``, and what goes out at controller_state_rate
(controller_state.py, robot_model.py).  Lifecycle publishers: only while the node is active (the
loop calls :meth:`publish_due` then only)."""
from __future__ import annotations

from ...shared.states import HOLD, STOPPING, TRACKING


class StateTopics:
    def __init__(self, node, loop, out):
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from sensor_msgs.msg import JointState

        from ..plumbing import names, qos
        from ..plumbing.wire import JointStateLayout, StampedVector3Layout
        self.loop, self.out = loop, out
        self.js_pub = node.create_lifecycle_publisher(JointState, names.JOINT_STATES, qos.STATE)
        self.ref_pub = node.create_lifecycle_publisher(JointState, "~/reference", qos.STATE)
        self.plat_pub = node.create_lifecycle_publisher(PointStamped, "~/platform", qos.STATE)
        self.pdes_pub = node.create_lifecycle_publisher(PointStamped, "~/platform_desired", qos.STATE)
        self.err_pub = node.create_lifecycle_publisher(Vector3Stamped, "~/tracking_error", qos.STATE)
        self.frame_prefix = names.frame_prefix(node, loop.shell.frame_prefix)      # e.g. 'robot1/'
        self.base_frame_id = self.frame_prefix + loop.shell.base_frame
        self.js_layout = JointStateLayout(loop.P.joint_names)
        self.point_layout = StampedVector3Layout(PointStamped, self.base_frame_id)
        self.vector_layout = StampedVector3Layout(Vector3Stamped, self.base_frame_id)
        # what goes out at controller_state_rate: each encode(sec, nsec, q, v) -> [(publisher, bytes)],
        # on its own period of the slot
        self.slow: list = []
        rate = loop.shell.controller_state_rate
        self.slow_decimation = max(1, int(round(loop.cfg.update_rate / rate))) if rate > 0 else 0
        # the groups on different periods of their slot (the cost spread over the loop's periods),
        # or together in one (False: where steady periods run between them, composed.py - each
        # busy period is one on the Python path, its hand-off included: the fewer the better)
        self.spread = True

    def _due(self, stamp: float):
        """(tick, the state group's phase or None, the slow encoder's index or None) at `stamp`:
        the three state groups go out once per state period, spread: on different periods when
        it is at least 3 long, all at once otherwise (phase -1); the slow ones
        (controller_state_rate) on periods 3, 4, ... of their slot (-3: all at once).  Not
        spread: everything at once on the first period of its slot."""
        loop = self.loop
        tick = int(round(stamp * loop.cfg.update_rate))
        dec = loop.shell.state_decimation
        k = tick % dec if dec > 1 else 0
        spread = self.spread
        phase = (k if k < 3 else None) if dec >= 3 and spread else (-1 if k == 0 else None)
        j = None
        if self.slow_decimation and loop.fb is not None:
            j = tick % self.slow_decimation - 3
            if not ((0 <= j < len(self.slow) and spread) or (j == -3 and (self.slow_decimation <= 3 or (self.slow and not spread)))):
                j = None
        return tick, phase, j

    def idle_at(self, stamp: float) -> bool:
        """Nothing goes out at `stamp` (a steady period may skip publish_due)."""
        _, phase, j = self._due(stamp)
        return phase is None and j is None

    def next_busy(self, tick: int) -> int:
        """The first tick >= `tick` at which something goes out (:meth:`_due`'s schedule, by
        arithmetic: a steady run's end is known when it starts)."""
        dec, spread = self.loop.shell.state_decimation, self.spread
        if dec >= 3 and spread:
            k = tick % dec
            nxt = tick if k < 3 else tick + dec - k
        else:
            nxt = tick + (-tick % dec)
        sd = self.slow_decimation
        if sd and self.loop.fb is not None:
            if sd <= 3 or (self.slow and not spread):
                nxt = min(nxt, tick + (-tick % sd))
            elif self.slow:
                j = tick % sd
                width = min(len(self.slow), sd - 3)
                nxt = min(nxt, tick if 3 <= j < 3 + width else tick + (3 - j if j < 3 else sd - j + 3))
        return nxt

    def publish_due(self, stamp: float) -> None:
        """(loop thread) What is due at `stamp` (:meth:`_due`)."""
        loop = self.loop
        _, phase, j = self._due(stamp)
        if phase is not None:
            for ph in ((phase,) if phase >= 0 else range(3)):
                self._publish_states(ph)
        if j is not None:
            fb, out, t = loop.fb, self.out, loop.sim_stamp
            for enc in (self.slow[j:j + 1] if j >= 0 else self.slow):
                for pub, data in enc(t.sec, t.nanosec, fb[0], fb[1]):
                    out(pub, data)

    def _publish_states(self, phase: int):
        loop = self.loop
        core, fb = loop.core, loop.fb
        if fb is None:
            return
        # the feedback's sim time: one clock in every bag; bytes from templates (bench: about half
        # the cost of a message publish)
        sec, nsec = loop.sim_stamp.sec, loop.sim_stamp.nanosec
        out = self.out
        moving = core.state in (HOLD, TRACKING, STOPPING)
        if phase == 2:
            out(self.js_pub, self.js_layout.encode(sec, nsec, fb[0], fb[1], core.command.last_tau))
        elif phase == 1 and core.command.last_des[0] is not None and moving:
            out(self.ref_pub, self.js_layout.encode(sec, nsec, core.command.last_des[0], core.command.last_des[1], core.command.feedforward.ff))
        elif phase == 0:            # the first period of the 1 kHz slot: FK shared with the core's check
            p = core.platform.point(fb[0])
            if p is None:
                return
            x, y, z = p
            out(self.plat_pub, self.point_layout.encode(sec, nsec, x, y, z))
            d = core.admission.desired_cartesian(core.snapshot(), loop.now) if moving else None
            if d is not None:
                px, py, pz = (float(c) for c in d[0])
                out(self.pdes_pub, self.point_layout.encode(sec, nsec, px, py, pz))
                out(self.err_pub, self.vector_layout.encode(sec, nsec, px - x, py - y, pz - z))
