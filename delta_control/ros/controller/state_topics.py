"""The controller's state topics: their values taken on the loop thread, their bytes made from
templates on its outbox's thread: ``joint_states``, ``~/reference`` (state_publish_rate, 100 Hz), ``~/platform``,
``~/platform_desired``, ``~/tracking_error``, and what goes out at controller_state_rate
(controller_state.py, robot_model.py).  Lifecycle publishers: only while the node is active (the
loop calls :meth:`publish_due` then only)."""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

from ..plumbing.msgs import sec_nsec
from ...control.tolerances import platform_point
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
        """(loop thread) What is due at `stamp` (:meth:`_due`): the values it needs taken now, its
        messages made from them on the output's thread (an Outbox job: the loop spends a few us)."""
        loop = self.loop
        _, phase, j = self._due(stamp)
        fb = loop.fb
        if fb is None or (phase is None and j is None):
            return
        core = loop.core
        cmd = core.command
        moving = core.state in (HOLD, TRACKING, STOPPING)
        t = loop.sim_stamp
        snap = core.snapshot() if moving and phase in (0, -1) else None
        v = TopicValues(t.sec, t.nanosec, fb[0], fb[1], cmd.last_tau, cmd.last_des[0], cmd.last_des[1], cmd.last_acc,
                        cmd.feedforward.ff, moving, core.robot, core.admission, snap, loop.now)
        self.out(None, partial(self.encode, v, phase, j))

    def publish_rows(self, stamps: list, cols: tuple, robot, admission, snap) -> None:
        """(loop thread, or the outbox's during a steady run) What is due at a steady run's
        periods (what :meth:`publish_due` takes after such ticks), at once: decided now for each
        stamp, their messages made in one job on the output's thread from cols (q, v, tau,
        q_des, v_des, a_des, ff: one row per stamp, copies)."""
        due = [(i, ph, j) for i, st in enumerate(stamps) for _, ph, j in (self._due(st),)
               if ph is not None or j is not None]
        if due:
            self.out(None, partial(self._encode_rows, due, stamps, cols, robot, admission, snap))

    def _encode_rows(self, due, stamps, cols, robot, admission, snap) -> list:
        q, v, tau, q_des, v_des, a_des, ff = (c.tolist() for c in cols)
        out = []
        for i, phase, j in due:
            out.extend(self.encode(TopicValues(*sec_nsec(stamps[i]), q[i], v[i], tuple(tau[i]),
                                               q_des[i], v_des[i], a_des[i], tuple(ff[i]), True, robot, admission,
                                               snap, stamps[i]), phase, j))
        return out

    def encode(self, s: "TopicValues", phase, j) -> list:
        """(the output's thread) [(publisher, bytes)] of the groups due (:meth:`_due`) for `s`."""
        out = []
        if phase is not None:
            for ph in ((phase,) if phase >= 0 else range(3)):
                self._states(ph, s, out)
        if j is not None:
            for enc in (self.slow[j:j + 1] if j >= 0 else self.slow):
                out.extend(enc(s))
        return out

    def _states(self, phase: int, s: "TopicValues", out: list) -> None:
        # the feedback's sim time: one clock in every bag; bytes from templates (bench: about half
        # the cost of a message publish)
        sec, nsec = s.sec, s.nanosec
        if phase == 2:
            out.append((self.js_pub, self.js_layout.encode(sec, nsec, s.q, s.v, s.tau)))
        elif phase == 1 and s.q_des is not None and s.moving:
            out.append((self.ref_pub, self.js_layout.encode(sec, nsec, s.q_des, s.v_des, s.ff)))
        elif phase == 0:            # the first period of the 1 kHz slot
            p = platform_point(s.robot.fast, s.q)
            if p is None:
                return
            x, y, z = p
            out.append((self.plat_pub, self.point_layout.encode(sec, nsec, x, y, z)))
            d = s.admission.desired_cartesian(s.snap, s.now) if s.snap is not None else None
            if d is not None:
                px, py, pz = (float(c) for c in d[0])
                out.append((self.pdes_pub, self.point_layout.encode(sec, nsec, px, py, pz)))
                out.append((self.err_pub, self.vector_layout.encode(sec, nsec, px - x, py - y, pz - z)))


class TopicValues(NamedTuple):
    """What the state topics of one tick are made from, taken on the loop thread (every field
    is replaced, never changed in place, by the tick that follows)."""
    sec: int
    nanosec: int
    q: list                 # rad, measured
    v: list                 # rad/s
    tau: tuple              # N m, the command
    q_des: object           # the reference sample commanded (None: none yet)
    v_des: object
    a_des: object
    ff: tuple               # N m, the model term
    moving: bool            # HOLD, TRACKING or STOPPING
    robot: object           # the DeltaRobot (its model's kernels)
    admission: object       # the core's, with snap: the desired Cartesian point (None: not due)
    snap: object
    now: float
