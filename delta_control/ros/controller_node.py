"""``controller``: 5 kHz PID with 1 kHz Delta dynamics feedforward, as a ROS 2 node.

    ros2 run delta_control controller --ros-args --params-file config/delta.yaml \\
        --params-file config/controller.yaml

Subscribes  /delta/servo/joint_feedback (sensor_msgs/JointState)
            ~/cartesian_trajectory (trajectory_msgs/MultiDOFJointTrajectory, one joint: the platform)
            ~/joint_trajectory (trajectory_msgs/JointTrajectory)
            ~/goal (geometry_msgs/PointStamped: a jerk-limited move planned here)
Publishes   /delta/servo/effort_command (std_msgs/Float64MultiArray, update_rate)
            /joint_states (measured), ~/reference (desired q, q_dot; effort = feedforward),
            ~/platform (FK of the measured joints), ~/platform_desired, ~/tracking_error
            (all state_publish_rate), ~/status (std_msgs/String, latched), /diagnostics
Lifecycle   a managed node (ros/lifecycle.py; `ros2 lifecycle set /controller ...` or
            `delta-control lifecycle /controller ...`):
              configure   topics, services, loop up; IDLE, not commanding
              activate    STARTING (re-seeded from the measured state, hold torque commanded) ->
                          drives enabled for this controller -> HOLD once they confirm; from a
                          FAULT it first clears the drives' and the controller's faults
              deactivate  IDLE, drives off (brakes); a FAULT deactivates by itself and stays latched
              cleanup / shutdown   drives off, everything torn down
The core (:mod:`control`) runs on a dedicated deadline thread (realtime) or once per received
feedback (lockstep); validation of incoming trajectories runs in the executor thread.
"""
from __future__ import annotations

import collections
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ..shared.states import COMMANDING, FAULT, HOLD, IDLE, STARTING, STOPPING, TRACKING, DriveReport, DriveState
from ..model.params import ParameterError
from .msgs import cartesian_trajectory_arrays, joint_trajectory_arrays
from .wire import BlockingTake, encode_float64_array

class StatusEvent(StrEnum):
    """What a ~/state message reports."""
    TRANSITION = "transition"     # the controller entered `state` (or its reason changed)
    REJECTED = "rejected"         # a target was rejected or dropped; the state is unchanged
    SUPERSEDED = "superseded"     # a newer target replaced one before it was validated
    NOTICE = "notice"             # e.g. a model mismatch flagged or cleared


@dataclass(frozen=True)
class NodeSettings:
    """The node's own settings (the core's are ControllerConfig); from the parameter table."""
    loop_mode: str
    servo_link: str                        # topics | in_process
    state_decimation: int                  # update_rate / state_publish_rate
    lockstep_feedback_timeout: float       # s
    diagnostics_period: float              # s
    marker_rate: float                     # Hz, 0 = off
    base_frame: str
    platform_joint: str
    mismatch_warn: float                   # N m
    start_lead: float                      # s
    max_start_delay: float                 # s
    max_points: int


def declare_controller(node):
    """Declare every parameter from the table (control/controller_params.py) and the robot's,
    and validate the whole (settings_from): a DeclaredParams, or ParameterError naming the key."""
    from ..control.controller_params import CONTROLLER_PARAMS
    from . import common as ros
    P = ros.declare_robot(node)
    v = ros.declare_table(node, CONTROLLER_PARAMS, P)
    settings_from(P, v)
    return ros.DeclaredParams(P, v, CONTROLLER_PARAMS)


def settings_from(P, v: dict):
    """(ControllerConfig, NodeSettings, LoopOptions) from validated parameter values (name ->
    value): the one code path for start-up and for live changes.  Raises ParameterError."""
    from ..control.controller_params import JOINT_LIMIT_KEYS, PID_KEYS
    from ..control.core import ControllerConfig
    from ..control.pid import PidGains
    from ..control.rt_loop import LoopOptions
    from ..control.stability import inertias_of, unstable_gain
    gains = []
    for name in P.joint_names:
        try:
            g = PidGains(**{k: v[f"gains.{name}.{k}"] for k in PID_KEYS})
        except ValueError as e:
            raise ParameterError(f"gains.{name}: {e}") from None
        for k in ("i_clamp", "u_clamp"):
            if getattr(g, k) > P.drive_torque_limit:
                raise ParameterError(f"gains.{name}.{k}: {getattr(g, k)} N m exceeds the drives' rating "
                                     f"robot.drive_torque_limit {P.drive_torque_limit} N m")
        why = unstable_gain(g, inertias_of(P), 1.0 / v["update_rate"])
        if why:
            raise ParameterError(f"gains.{name}: p {g.p:g}, i {g.i:g}, d {g.d:g}: {why}")
        gains.append(g)
    lim = {k: [] for k in JOINT_LIMIT_KEYS}
    robot_lim = {"max_velocity": P.max_velocity, "max_acceleration": P.max_acceleration,
                 "max_effort": P.drive_torque_limit}
    for name in P.joint_names:
        for k in JOINT_LIMIT_KEYS:
            x = v[f"joint_limits.{name}.{k}"]
            if x > robot_lim[k]:
                raise ParameterError(f"joint_limits.{name}.{k}: {x} exceeds the robot's {robot_lim[k]} "
                                     "(robot.* in config/delta.yaml); joint limits may only tighten it")
            lim[k].append(x if v[f"joint_limits.{name}.has_{k[4:]}_limits"] else robot_lim[k])
    update_rate, dynamics_rate, state_rate = v["update_rate"], v["dynamics_rate"], v["state_publish_rate"]
    if update_rate % dynamics_rate:
        raise ParameterError(f"dynamics_rate: {dynamics_rate} Hz must divide update_rate {update_rate} Hz")
    if state_rate > update_rate or update_rate % state_rate:
        raise ParameterError(f"state_publish_rate: {state_rate} Hz must divide update_rate {update_rate} Hz")
    joints = P.joint_names
    from ..model.robot import DeltaRobot
    g_home = max(abs(x) for x in DeltaRobot(P).fast.inverse_dynamics(P.home, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))[3])
    if g_home > v["torque_margin"] * min(lim["max_effort"]):
        raise ParameterError(f"robot.payload: {P.payload} kg needs {g_home:.1f} N m to hold at home, more than "
                             f"torque_margin x max_effort {v['torque_margin'] * min(lim['max_effort']):.1f} N m")
    from ..control.supervision import SupervisionLimits
    try:
        supervision = SupervisionLimits(
            following_error=tuple(v[f"supervision.{j}.following_error"] for j in joints),
            cartesian_following_error=v["supervision.cartesian.following_error"],
            max_joint_speed=v["supervision.max_joint_speed"], max_command_age=v["supervision.max_command_age"])
        cfg = ControllerConfig(
            supervision=supervision,
            mode=v["mode"], update_rate=update_rate, dynamics_rate=dynamics_rate,
            gains=tuple(gains), torque_limit=min(lim["max_effort"]), torque_margin=v["torque_margin"],
            feedback_timeout=v["feedback_timeout"], start_tolerance=v["start_tolerance"],
            velocity_tolerance=v["velocity_tolerance"], auto_approach=v["auto_approach"],
            max_cartesian_velocity=v["max_cartesian_velocity"],
            max_cartesian_acceleration=v["max_cartesian_acceleration"],
            approach_velocity=v["goal.max_velocity"], approach_acceleration=v["goal.max_acceleration"],
            approach_jerk=v["goal.max_jerk"], max_duration=v["max_duration"],
            stopped_velocity_tolerance=v["constraints.stopped_velocity_tolerance"],
            goal_time=v["constraints.goal_time"],
            joint_trajectory_tolerance=tuple(v[f"constraints.{j}.trajectory"] for j in joints),
            joint_goal_tolerance=tuple(v[f"constraints.{j}.goal"] for j in joints),
            cartesian_trajectory_tolerance=v["constraints.cartesian.trajectory"],
            cartesian_goal_tolerance=v["constraints.cartesian.goal"],
            allow_nonzero_velocity_at_trajectory_end=v["allow_nonzero_velocity_at_trajectory_end"],
            drive_enable_timeout=v["drive_enable_timeout"], ff_interpolation=v["ff_interpolation"],
            max_joint_velocity=tuple(lim["max_velocity"]), max_joint_acceleration=tuple(lim["max_acceleration"]),
            max_joint_effort=tuple(lim["max_effort"]))
    except ValueError as e:
        raise ParameterError(str(e)) from None
    shell = NodeSettings(
        loop_mode=v["loop_mode"], servo_link=v["servo_link"], state_decimation=update_rate // state_rate,
        lockstep_feedback_timeout=v["lockstep_feedback_timeout"], diagnostics_period=1.0 / v["diagnostics_rate"],
        marker_rate=v["marker_rate"], base_frame=v["base_frame"], platform_joint=v["platform_joint"],
        mismatch_warn=v["model_mismatch_warn"],
        start_lead=v["start_lead"], max_start_delay=v["max_start_delay"], max_points=v["max_points"])
    opts = LoopOptions(spin_margin_us=0.0,           # no clock of its own: the servo's feedback drives it
                       gc_mode=v["loop.gc_mode"], switch_interval_us=v["loop.switch_interval_us"],
                       sched_fifo=v["loop.thread_priority"])
    return cfg, shell, opts


from .common import LoopNode

CMD_TOPIC = "/delta/servo/effort_command"
DRIVE_STATE_TOPIC = "/delta/servo/drive_state"


class ControllerNode(LoopNode):
    """The controller's worker: from the lifecycle's configure to its cleanup (ros/lifecycle.py)."""

    def __init__(self, node, settings, lifecycle, bus=None):
        import rclpy
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import SetBool, Trigger
        from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

        from diagnostic_msgs.msg import DiagnosticStatus

        from . import common as ros
        from ..control.core import ControllerCore
        from .wire import publisher_gid
        from ..model.robot import DeltaRobot
        self.rclpy, self.ros = rclpy, ros
        self.node, self.settings, self.lifecycle = node, settings, lifecycle
        self.log = self.node.get_logger()
        self.robot = DeltaRobot(settings.P)
        self.cfg, self.shell, self.opts = settings_from(settings.P, settings.values)
        self.core = ControllerCore(self.robot, self.cfg)
        self.P = self.robot.params
        lock = self.shell.loop_mode == "lockstep"
        base = self.node.get_fully_qualified_name()            # e.g. /controller
        self.rt_node = rclpy.create_node("_controller_rt")
        # servo_link in_process: the servo's loop in this process runs `cycle` every period
        self.bus = bus if self.shell.servo_link in ("in_process", "auto") else None
        if self.shell.servo_link == "in_process" and bus is None:
            raise ParameterError("servo_link: in_process needs the servo in this process (ros2 run delta_control "
                                 "bringup); a controller of its own reaches its servo over topics")
        self.in_process = self.bus is not None
        self._sim_stamp = Time()
        self._cycle_stamp = -1.0
        self._published_stamp = -1.0
        if not self.in_process:
            # the hot path: feedback taken raw (with its sender) by a thread that blocks on it
            self.fb_raw_sub = self.rt_node.create_subscription(
                JointState, "/delta/servo/joint_feedback", lambda _m: None,
                ros.HOT_SUB_LOCKSTEP if lock else ros.HOT_SUB_REALTIME, raw=True)
        from .wire import JointStateLayout
        self.fb_layout = JointStateLayout(self.P.joint_names)
        # trust: at activate the controller binds feedback and drive state to the servo that
        # answered its enable (their publishers' GIDs); another source after that is a conflict
        self._bound: tuple[bytes, bytes] | None = None     # (feedback GID, drive-state GID)
        self._fb_sender = b""              # sender of the newest feedback (before binding)
        self._ds_sender = b""              # sender of the newest drive state
        self._fb_seen: dict[bytes, float] = {}   # feedback sender -> monotonic time of its newest message
        self._conflict = ""
        self.foreign_feedback = 0
        # the command publisher belongs to the node named /controller: the servo takes commands
        # from this publisher only (by its GID), found through that name in the ROS graph
        self.cmd_pub = None if self.in_process else self.node.create_publisher(Float64MultiArray, CMD_TOPIC,
                                                                                   ros.HOT_PUB)
        self.cmd_gid = b"" if self.in_process else publisher_gid(self.cmd_pub)
        # in process the loop hands what it publishes to a thread of its own (ros/outbox.py)
        if self.in_process:
            self.outbox = self.bus.outbox
            self._out = self.outbox.put
        else:
            self.outbox = None
            self._out = lambda pub, data: pub.publish(data)
        self.js_pub = self.rt_node.create_publisher(JointState, "/joint_states", ros.STATE)
        self.ref_pub = self.rt_node.create_publisher(JointState, f"{base}/reference", ros.STATE)
        self.plat_pub = self.rt_node.create_publisher(PointStamped, f"{base}/platform", ros.STATE)
        self.pdes_pub = self.rt_node.create_publisher(PointStamped, f"{base}/platform_desired", ros.STATE)
        self.err_pub = self.rt_node.create_publisher(Vector3Stamped, f"{base}/tracking_error", ros.STATE)
        self.status_pub = self.node.create_publisher(String, "~/status", ros.LATCHED_PUB)
        self.state_pub = self.node.create_publisher(DiagnosticStatus, "~/state", ros.LATCHED_PUB)
        self.status_counts = {e: 0 for e in StatusEvent}
        self.diag_pub = self.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # targets are coalesced: callbacks keep only the newest, a timer validates it (a burst of
        # messages must not hold the GIL away from the 5 kHz loop one validation after another)
        self._inbox = None
        self.superseded = 0
        # trajectories arrive as bytes: the point count is read first, and only a message within
        # max_points is deserialised (rclpy's deserialisation costs ~30 ms per 1000 points)
        self.node.create_subscription(MultiDOFJointTrajectory, "~/cartesian_trajectory",
                                      lambda b: self._receive_raw(self._on_cartesian, MultiDOFJointTrajectory,
                                                                  "cartesian trajectory", b), 100, raw=True)
        self.node.create_subscription(JointTrajectory, "~/joint_trajectory",
                                      lambda b: self._receive_raw(self._on_joint, JointTrajectory, "joint trajectory", b),
                                      100, raw=True)
        self.node.create_subscription(PointStamped, "~/goal", lambda m: self._receive(self._on_goal, m), 100)
        # the timer runs only while a target waits (a timer that wakes the executor 200 times a
        # second cost its thread ~20 % of a core here, and the loop its GIL time)
        self._validate_timer = ros.steady_timer(self.node, 0.005, self._validate_newest)
        self._validate_timer.cancel()
        # the drives' enable / disable / reset: services of the servo over DDS, or calls into the
        # servo of this process between two periods
        if self.in_process:
            from .in_process import InProcessDrives
            self.drives = InProcessDrives(self.bus, self._run_op, base)
        else:
            from .drive_client import TopicDrives
            self.drives = TopicDrives(rclpy)
        # the drives' state (latched, on every change) on the clients' thread, so that a service
        # callback waiting for the drives never blocks its delivery; the loop hands it to the core
        self._drive_report = DriveReport()
        self._drive_values: dict = {}
        # taken raw with its sender's GID by the loop thread (wire.SenderTake; rclpy's MessageInfo has no GID)
        from .wire import SenderTake
        self.drive_state_sub = None if self.in_process else SenderTake(self.rt_node.create_subscription(
            DiagnosticStatus, DRIVE_STATE_TOPIC, lambda _m: None, ros.LATCHED, raw=True))
        self._DiagnosticStatus = DiagnosticStatus
        from rcl_interfaces.msg import SetParametersResult
        self._SetParametersResult = SetParametersResult
        ros.steady_timer(self.node, self.shell.diagnostics_period, self._publish_diagnostics)
        ros.steady_timer(self.node, 0.05, self._publish_status)
        # the robot for RViz / Foxglove (our FK; URDF cannot express the closed chain)
        from visualization_msgs.msg import MarkerArray
        self.marker_pub = self.node.create_publisher(MarkerArray, "~/markers", 1)
        self._trail = collections.deque(maxlen=100)
        self._desired_sent = (None, 0.0)      # (reference, monotonic time) of the last desired path sent
        rate = self.shell.marker_rate
        if rate > 0:
            ros.steady_timer(self.node, 1.0 / rate, self._publish_markers)
        self._SetBool, self._Trigger, self._String, self._DiagArray = SetBool, Trigger, String, DiagnosticArray
        # preallocated messages for the loop
        from .wire import StampedVector3Layout
        self.js_layout = JointStateLayout(self.P.joint_names)
        self.point_layout = StampedVector3Layout(PointStamped, self.shell.base_frame)
        self.vector_layout = StampedVector3Layout(Vector3Stamped, self.shell.base_frame)
        self.ops: queue.Queue = queue.Queue()
        self.pending = collections.deque()
        self.fb = None                 # (q, v, stamp_s)
        self.fb_count = 0
        self.stale_ticks = 0
        self.commands = 0
        self.now = 0.0                 # controller time = the newest feedback's stamp (sim time)
        self.tick_us = collections.deque(maxlen=20000)
        self.ff_us = collections.deque(maxlen=5000)
        self.answer_us = collections.deque(maxlen=20000)   # feedback taken -> command published
        self._last_cmd = None
        self._peeked = None             # a feedback taken by the last look before a stale FAULT
        self._last_fb_wall = -1e9       # monotonic time of the newest feedback (any, republished too)
        self.resent = 0                 # lockstep: answers sent again for a republished state
        self.ff_updates = 0             # 1 kHz feedforward evaluations while TRACKING
        self.tracking_wall = 0.0        # s of wall time spent TRACKING
        self._track_prev = None
        self._first_cmd_wall = None
        self._last_status = None
        self.notes = collections.deque()           # the node's own log lines (the core has its events)
        self._status_lock = threading.Lock()       # ~/status is published from two threads
        self.fault_wall_time = 0.0
        self._status_queue = collections.deque()
        self._mismatch = False
        self._stop = threading.Event()
        self.loop = None
        self._last_state = self.core.state
        self._last_reason = self.core.reason
        self._drives_off_sent = False       # the drives asked off for the core's wants_drives_off
        self._transitions = collections.deque(maxlen=1000)   # "STATE: reason" per change (loop thread)
        self._status_open = False           # ~/status stays quiet until the name is known to be unique
        self.log.info(f"controller: mode {self.cfg.mode}, {self.shell.loop_mode} loop, PID {self.cfg.update_rate} Hz, "
                      f"dynamics {self.cfg.dynamics_rate} Hz; state {self.core.state}")

    # ------------------------------------------------------------ loop-thread plumbing
    def _service_ops(self):
        if self.in_process:
            servo = self.bus.servo
            self._drive_report = servo.bus_report if servo is not None else DriveReport()
        else:
            self._take_drive_state()
        r = self._drive_report            # first: an op (enable) must see the newest report
        if r is not self.core.drives:
            self.core.set_drives(r)
        self._drain_ops()
        while self.pending:
            ref = self.pending[0]
            if ref.t0 > self.now + 0.5 * self.cfg.dt:
                break
            self.pending.popleft()
            self.core.install(ref, self.now)

    def _decode_feedback(self, data: bytes, gid: bytes):
        """(q, v, stamp_s) from feedback bytes: the struct path for our layout, rclpy for another
        (joint names in another order); None, with the reason noted, for anything else."""
        if self._bound is not None and gid != self._bound[0]:
            self._source_conflict(f"joint feedback from a publisher that is not the activated servo (gid {gid.hex()})")
            return None
        self._fb_sender = gid
        d = self.fb_layout.decode(data)
        if d is None:
            from rclpy.serialization import deserialize_message
            from sensor_msgs.msg import JointState
            try:
                m = deserialize_message(data, JointState)
            except Exception as e:
                self._note_bad_feedback(f"undecodable joint feedback ({type(e).__name__})")
                return None
            names = list(m.name)
            if sorted(names) != sorted(self.P.joint_names) or len(m.position) != 3 or len(m.velocity) != 3:
                self._note_bad_feedback(f"joint feedback with names {names}, {len(m.position)} positions / "
                                        f"{len(m.velocity)} velocities")
                return None
            order = [names.index(n) for n in self.P.joint_names]
            d = (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, [m.position[i] for i in order],
                 [m.velocity[i] for i in order], None)
        stamp, q, v, _ = d
        if not all(math.isfinite(x) for x in q + v):
            self._note_bad_feedback("joint feedback with NaN/inf")
            return None
        return q, v, stamp

    def _note_bad_feedback(self, what):
        self.notes.append(f"ignored {what}")

    # ------------------------------------------------------------ trust (loop thread)
    def _take_drive_state(self) -> None:
        """The drives' latched state, taken raw with its sender (loop thread, between ticks)."""
        from rclpy.serialization import deserialize_message
        while True:
            m = self.drive_state_sub.take()
            if m is None:
                return
            data, gid = m
            if self._bound is not None and gid != self._bound[1]:
                self._source_conflict(f"a drive state from a publisher that is not the activated servo (gid {gid.hex()})")
                continue
            try:
                msg = deserialize_message(data, self._DiagnosticStatus)
            except Exception as e:
                self._note_bad_feedback(f"undecodable drive state ({type(e).__name__})")
                continue
            if gid != self._ds_sender:
                self.notes.append(f"drive state from publisher {gid.hex()}")
            self._ds_sender = gid
            self._on_drive_state(msg)

    def _source_conflict(self, why: str) -> None:
        """Another publisher on the bound feedback or drive state: never a switch of source; a
        FAULT after a controlled stop on the bound servo's feedback (said once per binding)."""
        self.foreign_feedback += 1
        if self._conflict:
            return
        self._conflict = why
        self.notes.append(f"source conflict: {why}")
        if self.core.state in COMMANDING and self.fb is not None:
            q, v, _ = self.fb
            self.core.request_stop(self.now, q, v, f"source conflict: {why}", FAULT)
            self._after_core()

    def _bind(self) -> str:
        """(loop thread, after the drives confirmed) bind to the servo whose feedback and drive
        state arrived: '' or why not."""
        if self.in_process:
            return ""
        d = self._drive_values.get("feedback_gid", "")
        if d != self._fb_sender.hex():
            return (f"the drive state names feedback publisher {d or '-'} but feedback comes from "
                    f"{self._fb_sender.hex() or '-'}")
        self._bound, self._conflict = (self._fb_sender, self._ds_sender), ""
        return ""

    def _after_core(self) -> None:
        """Loop thread, after every core call: leaving motion for FAULT commands the drives off."""
        st, why = self.core.state, self.core.reason
        if why is not self._last_reason or st != self._last_state:
            # every transition reaches ~/status, however briefly it lasted (the status timer
            # alone would miss a TRACKING shorter than its period)
            self._last_reason = why
            self._transitions.append((st, why, StatusEvent.TRANSITION, self.now, self.core.result))
            if self._status_open:
                # published from the loop thread at once: its send time (the time a recorder
                # logs) is the time of the change, however busy the executor thread is
                self._flush_transitions()
        if st != self._last_state:
            if st in (FAULT, STOPPING):
                self.pending.clear()
            if st in (FAULT, IDLE):
                self._bound = None            # the next activate binds again
            if (st == FAULT and self._last_state != STOPPING) or (st == STOPPING and why.endswith("(FAULT)")):
                self.fault_wall_time = time.time()        # for measured detection times (bench)
            self._last_state = st
        if self.core.wants_drives_off != self._drives_off_sent:
            self._drives_off_sent = self.core.wants_drives_off
            if self._drives_off_sent:
                self._drives_off_async()

    def _drives_off_async(self) -> None:
        """Stopping is an action: ask the drives for torque off + brakes now (from the loop
        thread); their own watchdog brakes too if this request is lost."""
        self.notes.append(self.drives.disable_now())

    def _command(self, tau):
        self._last_cmd = encode_float64_array(tau)              # bytes from rclpy's own template
        self.cmd_pub.publish(self._last_cmd)
        self.commands += 1

    def _publish_due(self, k: int) -> None:
        """The three state groups go out once per state period (k: the period's index within it),
        on different periods when it is at least 3 long (spreading the publish cost), all at once
        otherwise."""
        dec = self.shell.state_decimation
        if dec >= 3:
            if k < 3:
                self._publish_states(k)
        elif k == 0:
            for phase in range(3):
                self._publish_states(phase)

    def _publish_states(self, phase: int):
        """Spread the 1 kHz state topics over the ticks of one state period."""
        core, fb = self.core, self.fb
        if fb is None:
            return
        # the feedback's sim time: one clock in every bag; bytes from templates (bench: about half
        # the cost of a message publish)
        sec, nsec = self._sim_stamp.sec, self._sim_stamp.nanosec
        out = self._out
        if phase == 0:
            out(self.js_pub, self.js_layout.encode(sec, nsec, fb[0], fb[1], core.last_tau))
        elif phase == 1 and core.last_des[0] is not None and core.state in (HOLD, TRACKING, STOPPING):
            out(self.ref_pub, self.js_layout.encode(sec, nsec, core.last_des[0], core.last_des[1], core.ff))
        elif phase == 2:
            try:
                x, y, z = self.robot.fast.fk(*fb[0])
            except Exception:
                return
            out(self.plat_pub, self.point_layout.encode(sec, nsec, x, y, z))
            d = core.desired_cartesian(self.now) if core.state in (HOLD, TRACKING, STOPPING) else None
            if d is not None:
                px, py, pz = (float(c) for c in d[0])
                out(self.pdes_pub, self.point_layout.encode(sec, nsec, px, py, pz))
                out(self.err_pub, self.vector_layout.encode(sec, nsec, px - x, py - y, pz - z))

    def _step_core(self, now, q, v, fb_time):
        t0 = time.perf_counter_ns()
        tracking = self.core.state == TRACKING
        tau = self.core.tick(now, q, v, fb_time)
        self._after_core()
        if tracking:
            self.ff_updates += self.core.did_ff
            w = time.monotonic()
            if self._track_prev is not None and w - self._track_prev < 0.1:
                self.tracking_wall += w - self._track_prev
            self._track_prev = w
        else:
            self._track_prev = None
        dt = (time.perf_counter_ns() - t0) / 1e3
        self.tick_us.append(dt)
        if self.core.did_ff:
            self.ff_us.append(dt)
        return tau

    # ------------------------------------------------------------ the loop: one answer per feedback
    def _run(self):
        """The servo's feedback drives the controller (the plant owns time, as a drive bus's sync
        cycle does): block in an rcl wait set (GIL released), take the newest feedback raw, run
        one tick at its stamp, publish one command (bytes), then - after the answer - the state
        topics every state_decimation-th period.  The same loop serves both modes:
          realtime  the servo publishes every period; no feedback for feedback_timeout (wall)
                    while commanding -> FAULT
          lockstep  the servo steps once per command; a command not answered within
                    lockstep_feedback_timeout (wall) -> FAULT; a republished state already
                    answered is skipped."""
        self._setup_thread()
        lock = self.shell.loop_mode == "lockstep"
        limit = self.shell.lockstep_feedback_timeout if lock else self.cfg.feedback_timeout
        take = BlockingTake(self.rt_node, self.fb_raw_sub)
        dec, rate = self.shell.state_decimation, self.cfg.update_rate
        last_stamp = commanded_stamp = -1.0
        sent_at = None                         # wall (monotonic) of the unanswered command (lockstep)
        while not self._stop.is_set():
            take.wait(min(0.05, limit))
            t_take = time.perf_counter_ns()
            f, newest = None, self._peeked
            self._peeked = None
            seen, bound, t_seen = self._fb_seen, self._bound, time.monotonic()
            while True:                        # drain: the newest valid feedback wins
                m = take.take()
                if m is None:
                    break
                gid = m[1]
                if bound is not None and gid != bound[0]:       # every sender is checked, not only the newest
                    self._source_conflict(f"joint feedback from a publisher that is not the activated servo "
                                          f"(gid {gid.hex()})")
                    continue
                seen[gid] = t_seen
                newest = m
            if newest is not None:
                f = self._decode_feedback(*newest)
            now_w = time.monotonic()
            if f is None:
                self._service_ops()            # enable/disable must work without feedback too
                if self.core.state in COMMANDING:
                    since = sent_at if lock else (self._last_fb_wall if self.fb is not None else None)
                    # (one short last look first: after a host-wide stall the servo needs a moment)
                    if since is not None and now_w - since > limit and not (take.wait(0.02) and self._peek(take)):
                        what = ("no answer to the last command" if lock else "no joint feedback")
                        self.core.fault(f"stale feedback: {what} for {1e3 * (now_w - since):.0f} ms (limit "
                                        f"{1e3 * limit:.0f} ms); commands stopped")
                        self._after_core()
                        sent_at = None
                    # lockstep: a state that arrived before enable was never answered: answer it now
                    if lock and self.fb is not None and commanded_stamp < last_stamp:
                        f = self.fb
                if f is None:
                    continue
            q, v, stamp = f
            if stamp < last_stamp - 0.5 * self.cfg.dt:
                self._clock_restarted(last_stamp, stamp)
                last_stamp = commanded_stamp = -1.0
            self.fb, last_stamp, self._last_fb_wall = f, max(last_stamp, stamp), now_w
            self.fb_count += 1
            if stamp <= commanded_stamp:
                # lockstep: the servo republishes a state while it waits for a command: our answer
                # to it was lost (e.g. sent before its reader matched): answer it again
                if lock and stamp == commanded_stamp and self._last_cmd is not None and self.core.state in COMMANDING:
                    self.cmd_pub.publish(self._last_cmd)
                    self.resent += 1
                    self.commands += 1              # every publish counts (the bag sees them all)
                    sent_at = now_w
                continue
            sent_at = None
            tau = self._tick_at(stamp, q, v)
            if tau is not None:
                self._command(tau)
                commanded_stamp, sent_at = stamp, now_w
                self.answer_us.append((time.perf_counter_ns() - t_take) / 1e3)
                if self._first_cmd_wall is None:
                    self._first_cmd_wall = now_w
            self._publish_due(int(round(stamp * rate)) % dec if dec > 1 else 0)

    def _clock_restarted(self, old: float, new: float) -> None:
        """The servo's sim time went back (a new servo, or its sim rebuilt): targets waiting on
        the old clock are dropped and said so (they would wait, or start at once)."""
        dropped = len(self.pending)
        self.pending.clear()
        self.notes.append(f"servo clock restarted ({old:.4f} s -> {new:.4f} s)")
        if dropped:
            self._queue_status(f"the servo's clock restarted ({old:.3f} s -> {new:.3f} s): {dropped} waiting "
                               "target(s) stamped on the old clock dropped (resend them)", StatusEvent.REJECTED)

    def _tick_at(self, stamp: float, q, v):
        """One tick at the feedback's sim time, after the queued operations: the torque or None."""
        self.now = stamp
        ns = int(round(stamp * 1e9))
        self._sim_stamp.sec, self._sim_stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self._service_ops()
        return self._step_core(stamp, q, v, stamp)

    # ------------------------------------------------------------ in process: one period of the servo's loop
    def cycle(self, stamp: float, q, v):
        """servo_link in_process: the servo's loop thread calls this every period with the
        drives' report of the state sampled now (sim time `stamp`, q rad, v rad/s) and applies
        the returned torque (or nothing: None) in the period that follows.  The operations
        queued by the executor thread run here, between two periods."""
        now_w = time.monotonic()
        if stamp < self._cycle_stamp - 0.5 * self.cfg.dt:
            self._clock_restarted(self._cycle_stamp, stamp)
            self._published_stamp = -1.0
        self._cycle_stamp = stamp
        self.fb, self._last_fb_wall = (q, v, stamp), now_w
        self.fb_count += 1
        tau = self._tick_at(stamp, q, v)
        if tau is not None:
            self.commands += 1
            if self._first_cmd_wall is None:
                self._first_cmd_wall = now_w
        if stamp != self._published_stamp:     # (lockstep, nobody commanding: time stands still)
            self._published_stamp = stamp
            dec = self.shell.state_decimation
            self._publish_due(int(round(stamp * self.cfg.update_rate)) % dec if dec > 1 else 0)
        return tau

    def _peek(self, take) -> bool:
        """Is there a feedback to take now?  (It is taken and kept as self._peeked.)"""
        m = take.take()
        self._peeked = m
        return m is not None

    def _setup_thread(self) -> None:
        from dataclasses import replace

        from ..control.rt_loop import apply_thread_options
        realtime = self.shell.loop_mode == "realtime"      # lockstep: normal priority
        for note in apply_thread_options(self.opts if realtime else replace(self.opts, sched_fifo=0)):
            self.notes.append(f"controller loop: {note}")

    # ------------------------------------------------------------ targets (executor thread)
    def _reject(self, what, msg):
        self.log.error(f"{what} rejected: {msg}; robot keeps {self.core.state}")
        self._queue_status(f"{what} rejected: {msg}", StatusEvent.REJECTED)

    def _start_time(self, header):
        """Controller (sim) time at which the trajectory starts: now + start_lead, or the
        header.stamp if that is later (stamps are on the controller's clock: the servo's sim
        time).  A stamp further than max_start_delay from that clock is rejected: it is on
        another clock (wall time?) or a mistake, and the robot would wait for it silently."""
        from ..control.core import TrajectoryRejected
        t = self.now + self.shell.start_lead
        st = header.stamp.sec + header.stamp.nanosec * 1e-9
        if st == 0:
            return t
        lim = self.shell.max_start_delay
        if abs(st - self.now) > lim:
            raise TrajectoryRejected(
                f"header.stamp {st:.3f} s is {st - self.now:+.3f} s from the controller's clock ({self.now:.3f} s, "
                f"the servo's sim time); more than max_start_delay {lim:g} s apart - a stamp on another clock? "
                "Send 0 to start now")
        return max(t, st)

    def _prepare(self, what, fn):
        from ..control.core import TrajectoryRejected
        try:
            ref = fn()
        except TrajectoryRejected as e:
            self._reject(what, str(e))
            return
        except Exception as e:            # a malformed message must not kill the node
            self._reject(what, f"{type(e).__name__}: {e}")
            return
        if ref.t0 < self.now:
            if ref.after_tracking:
                # a preemption must start exactly where the running reference will be
                self._reject(what, f"validation took longer than start_lead ({self.shell.start_lead * 1e3:.1f} ms) "
                                   "while preempting a moving trajectory; resend with a later header.stamp")
                return
            ref.t0 = self.now       # from HOLD the robot is at rest: starting late changes nothing
        self.pending.clear()              # the newest target wins
        self.pending.append(ref)
        delay = ref.t0 - self.now
        self.log.info(f"{what} accepted: {ref.label}, {(ref.n - 1) * self.cfg.dt:.3f} s, starts in "
                      f"{1e3 * delay:.1f} ms")
        if delay > self.shell.start_lead + self.cfg.dt:     # a wait nobody would otherwise see
            self._queue_status(f"{what} accepted: starts at t={ref.t0:.3f} s of sim time, in {delay:.3f} s "
                               "(its header.stamp)", StatusEvent.NOTICE)

    def _receive(self, handler, msg):
        if self._inbox is not None:
            self.superseded += 1
            self._queue_status(f"target superseded by a newer one before validation ({self.superseded} so far)",
                               StatusEvent.SUPERSEDED)
        self._inbox = (handler, msg, self.core.epoch)
        if self._validate_timer.is_canceled():
            self._validate_timer.reset()

    def _receive_raw(self, handler, msg_type, what, data: bytes):
        """Bytes of a trajectory: count its points before anything is deserialised."""
        from .wire import trajectory_point_count
        try:
            n = trajectory_point_count(data)
        except ValueError as e:
            self._reject(what, f"malformed message: {e}")
            return
        lim = self.shell.max_points
        if n > lim:
            self._reject(what, f"{n} points exceed max_points {lim} (not read: deserialising it would stall "
                               f"the node); sample the trajectory more sparsely - points are interpolated")
            return
        self._receive(lambda b: self._deserialize_then(handler, msg_type, what, b), data)

    def _deserialize_then(self, handler, msg_type, what, data):
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, msg_type)
        except Exception as e:
            self._reject(what, f"cannot deserialise: {type(e).__name__}: {e}")
            return
        handler(msg)

    def _validate_newest(self):
        self._validate_timer.cancel()
        item, self._inbox = self._inbox, None
        if item is None:
            return
        handler, msg, epoch = item
        if epoch != self.core.epoch:
            self._queue_status("a target received before the controller was last enabled, reset, disabled or "
                               "faulted was dropped (resend it)", StatusEvent.REJECTED)
            return
        handler(msg)

    def _on_cartesian(self, msg):
        def fn():
            from ..control.core import TrajectoryRejected
            if self.shell.loop_mode == "lockstep" and self.fb is None:
                raise TrajectoryRejected("no feedback yet")
            if msg.header.frame_id not in ("", self.shell.base_frame):
                raise TrajectoryRejected(f"header.frame_id {msg.header.frame_id!r} is not the base frame "
                                         f"{self.shell.base_frame!r}")
            if list(msg.joint_names) != [self.shell.platform_joint]:
                raise TrajectoryRejected(f"joint_names must be [{self.shell.platform_joint!r}] (the platform, "
                                         f"platform_joint), got {list(msg.joint_names)}")
            start = self._start_time(msg.header)
            t, p, v, a = cartesian_trajectory_arrays(msg)
            return self.core.prepare_cartesian(t, p, v, a, start=start, snap=self._snapshot(),
                                               label=f"cartesian trajectory ({len(t)} points)")
        self._prepare("cartesian trajectory", fn)

    def _on_joint(self, msg):
        def fn():
            t, q, qd, qdd = joint_trajectory_arrays(msg, self.P.joint_names)     # names checked first
            start = self._start_time(msg.header)
            return self.core.prepare_joint(t, q, qd, qdd, start=start, snap=self._snapshot(),
                                           label=f"joint trajectory ({len(t)} points)")
        self._prepare("joint trajectory", fn)

    def _on_goal(self, msg):
        def fn():
            from ..control.core import TrajectoryRejected
            if msg.header.frame_id not in ("", self.shell.base_frame):
                raise TrajectoryRejected(f"header.frame_id {msg.header.frame_id!r} is not {self.shell.base_frame!r}")
            return self.core.prepare_goal([msg.point.x, msg.point.y, msg.point.z], start=self.now + self.shell.start_lead,
                                          snap=self._snapshot())
        self._prepare("goal", fn)

    def on_params(self, params):
        """Live parameters (the table's `live` ones; rclpy refuses the read-only ones before this
        is called): the new values go through the same checks and config code as at start-up
        (settings_from), and the result is applied between two ticks (ControllerCore.reconfigure:
        gains bumpless, limits and constraints for the next target and the next check).
        `mode` changes only while not TRACKING (in HOLD every mode commands the same)."""
        from ..model.robot import DeltaRobot
        try:
            values, P = self.settings.proposed(params)      # robot.payload: the model's (the servo has its own)
            cfg, shell, _ = settings_from(P, values)
        except ValueError as e:                             # ParameterError is one
            return self._SetParametersResult(successful=False, reason=str(e))
        robot = None if P is self.P else DeltaRobot(P)
        def apply():
            if self.core.state == TRACKING and (cfg.mode != self.core.cfg.mode or robot is not None):
                what = "mode" if cfg.mode != self.core.cfg.mode else "robot.payload"
                return f"{what}: cannot change while TRACKING ({self.core.reason}); nothing changed"
            self.core.reconfigure(cfg)
            if robot is not None:
                self.core.set_robot(robot)
            return ""
        r = self._run_op(apply)
        if isinstance(r, tuple):                       # the loop did not answer: nothing changed
            return self._SetParametersResult(successful=False, reason=r[1])
        if r:
            return self._SetParametersResult(successful=False, reason=r)
        self.settings.take(values, P)
        self.shell, self.cfg = shell, self.core.cfg
        if robot is not None:
            self.robot, self.P = robot, robot.params
        self.notes.append("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return self._SetParametersResult(successful=True)

    def _snapshot(self):
        """The core's reference state, taken on the loop thread between two ticks: admission
        validates against it here, and the tick starts the result only if the controller is
        still in that state and epoch."""
        from ..control.core import ReferenceSnapshot, TrajectoryRejected
        snap = self._run_op(self.core.snapshot)
        if not isinstance(snap, ReferenceSnapshot):
            raise TrajectoryRejected(f"not validated: {snap[1]}")
        return snap

    # ------------------------------------------------------------ the drives' state (clients' thread)
    def _on_drive_state(self, msg):
        vals = {kv.key: kv.value for kv in msg.values}
        try:
            state = DriveState(vals.get("state", "unknown"))
        except ValueError:
            state = DriveState.UNKNOWN
        report = DriveReport(state, vals.get("fault_reason", ""), vals.get("owner_gid", "") == self.cmd_gid.hex(),
                             vals.get("brake_engaged", "True") == "True")
        self._drive_values = vals
        if self._bound is not None and vals.get("feedback_gid") != self._bound[0].hex():
            self._source_conflict(f"the drive state names another feedback publisher ({vals.get('feedback_gid')})")
            return
        if report != self._drive_report:
            self._drive_report = report           # the loop hands it to the core on its next tick
            self.notes.append(f"{report.describe()}"
                                    + (f"; owner {vals.get('owner_node') or '-'}" if state == DriveState.ENABLED else ""))

    # ------------------------------------------------------------ services (they call the servo)
    def _wait_left_starting(self, timeout: float) -> None:
        t_end = time.monotonic() + timeout
        while self.core.state == STARTING and time.monotonic() < t_end:
            time.sleep(0.005)

    def _ready_to_enable(self, resetting: bool = False) -> str:
        """'' when the controller may enable now, else why not (waits, bounded, for fresh feedback
        and the drives' report).  Nothing changes here: a refusal leaves a FAULT latched."""
        t_end = time.monotonic() + 8.0        # fresh feedback from the servo that is there now
        while time.monotonic() - self._last_fb_wall > 0.5 and time.monotonic() < t_end:
            time.sleep(0.01)                  # (a restarted servo can take seconds to be discovered)
        if self.fb is None:
            return "no joint feedback from the servo (is /mujoco_servo configured?)"
        if time.monotonic() - self._last_fb_wall > 0.5:
            return f"no joint feedback from the servo for {time.monotonic() - self._last_fb_wall:.1f} s"
        while self._drive_report.state == DriveState.UNKNOWN and time.monotonic() < t_end:
            time.sleep(0.01)                  # the latched drive state comes on its own topic
        d = self._drive_report
        if d.state == DriveState.UNKNOWN:
            return "the drives have not reported their state (/delta/servo/drive_state) yet; not enabling"
        if not resetting and self.core.state == FAULT:
            return f"in FAULT ({self.core.reason}): activate again to reset it"
        if not resetting and d.state == DriveState.FAULT:
            return f"{d.describe()}: activate again to reset it"
        if d.state == DriveState.ENABLED and not d.owned:
            return (f"{d.describe()} (owner {self._drive_values.get('owner_node') or '?'}, gid "
                    f"{self._drive_values.get('owner_gid') or '?'}): another controller owns the drives; not enabling")
        return self._one_servo()

    def _enable_sequence(self, after_reset: bool = False) -> tuple[bool, str]:
        """IDLE -> STARTING (re-seeded from the measured state, hold torque commanded) -> drives
        enabled for this controller's publisher -> HOLD once the drives' report confirms it."""
        if self.core.state in (HOLD, TRACKING):
            return True, f"already {self.core.state}; {self._drive_report.describe()}"
        why = self._ready_to_enable()
        if why:
            return False, why
        ok, msg = self._run_op(lambda: self.core.enable(self.now, self.fb[0], self.fb[1], after_reset))
        if not ok:
            return False, msg
        # the servo looks its owner up in the ROS graph (names can take a second to resolve)
        ok, smsg = self.drives.enable()
        if not ok:
            self._run_op(self.core.disable)
            return False, f"drives did not enable: {smsg}; controller back to IDLE"
        self._wait_left_starting(self.cfg.drive_enable_timeout + 1.0)
        st = self.core.state
        if st in (HOLD, TRACKING):
            why = self._run_op(self._bind)
            if why:
                self._controlled_stop(f"not bound to one servo: {why}")
                self.drives.disable()
                return False, f"{why}; controller IDLE, drives off"
            return True, f"{self.core.reason}; drives: {smsg}; bound to the servo's feedback and drive state"
        if st == STARTING:
            self._run_op(self.core.disable)
            self.drives.disable()
            return False, f"the drives did not confirm ({self._drive_report.describe()}); controller IDLE, drives off"
        return False, f"{st}: {self.core.reason}"

    def _one_servo(self) -> str:
        """'' if joint feedback comes from exactly one publisher now (within 0.5 s) and the drive
        state from the same process, else why not: a stray publisher on either topic, and the
        controller does not choose between them.  (A crashed servo's endpoints can linger in the
        graph for its DDS lease: what counts is who publishes.)"""
        if self.in_process:
            return ""                         # the servo of this process, by construction
        from .wire import same_participant
        now = time.monotonic()
        live = [g for g, t in list(self._fb_seen.items()) if now - t < 0.5]
        t_end = now + 2.0                     # the drive state repeats every 0.5 s: wait for this servo's
        while len(live) == 1 and not same_participant(self._ds_sender, live[0]) and time.monotonic() < t_end:
            time.sleep(0.02)
        if len(live) != 1:
            return (f"joint feedback from {len(live)} publishers ({', '.join(g.hex() for g in live)}); the controller "
                    "binds to one servo only: not enabling")
        if not same_participant(self._ds_sender, live[0]):
            return (f"the drive state ({self._ds_sender.hex() or 'none'}) and the joint feedback ({live[0].hex()}) "
                    "come from different processes: not enabling")
        return ""

    # ------------------------------------------------------------ lifecycle (executor thread)
    def activate(self) -> tuple[bool, str]:
        """inactive -> active: the drives enabled for this controller and HOLD at the measured
        position.  From a FAULT (the controller leaves active on one) activating is the reset:
        the drives' and the controller's faults are cleared first, then it enables re-seeded
        from the measured state."""
        if self.core.state == FAULT or self._drive_report.state == DriveState.FAULT:
            ok, msg = self._reset_sequence()
        else:
            ok, msg = self._enable_sequence()
        if not ok:
            self._queue_status(f"activate refused: {msg}", StatusEvent.REJECTED)
        return ok, msg

    def deactivate(self) -> str:
        """active -> inactive: a controlled stop (on the path while tracking), the drives off, then
        IDLE (a FAULT stays latched: activate resets it)."""
        self._controlled_stop("deactivate requested")
        ok, smsg = self.drives.disable()
        return f"controller {self.core.state} ({self.core.reason}); drives: {smsg}"

    def _controlled_stop(self, why: str, wall_timeout: float = 10.0) -> None:
        """Stop category 1 from any commanding state: the core brings the arm to rest, asks for
        the drives off and ends in IDLE; wait for that (bounded: the stop's own bound in sim time,
        and wall_timeout for a sim that runs slower than real time)."""
        if self.core.state not in COMMANDING or self.fb is None:
            return
        fb = self.fb
        self._run_op(lambda: self.core.request_stop(self.now, fb[0], fb[1], why, IDLE))
        t_end = time.monotonic() + wall_timeout
        while self.core.state in COMMANDING and time.monotonic() < t_end and self.alive():
            time.sleep(0.005)
        if self.core.state in COMMANDING:        # the loop is stuck or the servo gone: cut
            self._run_op(self.core.disable, timeout=0.5)

    def _reset_sequence(self) -> tuple[bool, str]:
        """Clear the drives' and the controller's faults, then enable (re-seeded from the
        measured state).  Every check comes first: a refusal leaves the FAULT latched as it was."""
        why = self._ready_to_enable(resetting=True)
        if why:
            return False, f"{why}; the FAULT stays latched"
        msg_d = "no fault"
        if self._drive_report.state == DriveState.FAULT:
            ok_d, msg_d = self.drives.reset()
            t_end = time.monotonic() + 1.0       # the drives' new state arrives on its own topic
            while ok_d and self._drive_report.state == DriveState.FAULT and time.monotonic() < t_end:
                time.sleep(0.005)
            if not ok_d or self._drive_report.state == DriveState.FAULT:
                return False, f"the drives were not reset ({msg_d}); the FAULT stays latched"
        old = self.core.reason if self.core.state == FAULT else ""
        self._run_op(self.core.clear_fault)
        ok, msg = self._enable_sequence(after_reset=True)
        if not ok and old:                       # the enable itself failed: latched again, with both reasons
            self._run_op(lambda: self.core.fault(f"{old} (activate refused: {msg})"))
        return ok, (f"{msg}; faults reset (drives: {msg_d})" if ok else msg)

    def prepare_exit(self) -> None:
        """Every exit path (shutdown, SIGINT, SIGTERM): a controlled stop, then drives off (brakes
        on) before going quiet."""
        if self.core.state not in COMMANDING and not self._drive_report.owned:
            return
        if self.alive():
            self._controlled_stop("exit requested", wall_timeout=5.0)
            time.sleep(0.05)              # the stop's last ~/status and ~/state leave before the writers go
        ok, msg = self.drives.disable(timeout=1.0)
        (self.log.info if ok else self.log.warn)(f"exit: drives {'off' if ok else 'not confirmed off'}: {msg}")

    # ------------------------------------------------------------ status and diagnostics (executor thread)
    def _publish_status(self):
        if self.core.state == FAULT and not self._stop.is_set():
            self.lifecycle.leave_active()        # a FAULT leaves active (activate resets it)
        ev, notes = self.core.events, self.notes
        while ev or notes:
            line = ev.pop(0) if ev else notes.popleft()
            # rclpy binds a severity to each call site: one call per severity
            if line.startswith(("FAULT", "trajectory rejected", "goal rejected", "rejected")):
                self.log.error(line)
            else:
                self.log.info(line)
        # a sustained integral means the model's gravity/inertia is off: most often a payload that
        # differs from robot.payload.  Said once per episode, cleared when it goes away.
        warn = self.shell.mismatch_warn
        integ = self.core.integral_peak if self.core.state == HOLD else 0.0
        if warn > 0 and integ > warn and not self._mismatch:
            self._mismatch = True
            self._queue_status(f"model mismatch: the PID integral carries {integ:.1f} N m (> {warn:g}); is the "
                               f"payload {self.P.payload} kg of robot.payload right?", StatusEvent.NOTICE)
        elif self._mismatch and integ < 0.5 * warn and self.core.state == HOLD:
            self._mismatch = False
            self._queue_status(f"model mismatch cleared (integral {integ:.1f} N m)", StatusEvent.NOTICE)
        if not self._status_open:
            if not (self.lifecycle.name_unique or self.core.state in COMMANDING):
                return
            self._status_open = True
        with self._status_lock:
            while self._status_queue:             # rejections: every one is announced
                self._emit(*self._status_queue.popleft())
        self._flush_transitions()                 # and every state change, in order
        with self._status_lock:
            if (self.core.state, self.core.reason) != self._last_status:
                self._emit(self.core.state, self.core.reason, StatusEvent.TRANSITION, self.now, self.core.result)

    def _queue_status(self, reason: str, event: "StatusEvent") -> None:
        self._status_queue.append((self.core.state, reason, event, self.now))

    def _flush_transitions(self) -> None:
        """Publish the queued state changes in order (loop or executor thread)."""
        with self._status_lock:
            while self._transitions:
                st, why, event, t, result = self._transitions.popleft()
                if (st, why) != self._last_status:
                    self._emit(st, why, event, t, result)

    def _emit(self, state, reason: str, event: "StatusEvent", t: float, result=None) -> None:
        """One status line on ~/status ("STATE: reason") and the same, structured, on ~/state
        (clients read the state from there instead of parsing prefixes; `result`: the last
        trajectory's TrajectoryResult, empty while one runs).  Holds _status_lock."""
        if event == StatusEvent.TRANSITION:
            self._last_status = (state, reason)
        self.status_counts[event] += 1
        self.status_pub.publish(self._String(data=f"{state}: {reason}"))
        level = 2 if state == FAULT else (1 if event == StatusEvent.REJECTED else 0)
        self.state_pub.publish(self.ros.diag_status(
            "delta_control: controller state", "controller", level, reason,
            {"state": state, "reason": reason, "event": event, "sim_time_s": f"{t:.6f}", "result": result or "",
             **{f"{e}_count": n for e, n in self.status_counts.items()}}))

    def _publish_markers(self):
        from .markers import robot_markers
        fb = self.fb
        if fb is None or self.marker_pub.get_subscription_count() == 0:
            return
        try:
            self._trail.append(self.robot.fast.fk(*fb[0]))
            # building a MarkerArray costs ~0.1 ms per point here, with the GIL held: the desired
            # path (<= 100 points) goes out when it changes and every 2 s (RViz keeps it meanwhile)
            ref, now = self.core.ref, time.monotonic()
            desired = None
            if ref is not None and ref.p is not None and (ref is not self._desired_sent[0]
                                                          or now - self._desired_sent[1] > 2.0):
                desired = ref.p[:: max(1, ref.n // 100)]
                self._desired_sent = (ref, now)
            self.marker_pub.publish(robot_markers(self.P, fb[0], desired, list(self._trail),
                                                  self.shell.base_frame, self._sim_time_msg()))
        except Exception as e:       # a pose FK cannot close: skip the frame, say why once
            self.notes.append(f"markers skipped: {e}")

    def _sim_time_msg(self):
        """The sim time of the newest feedback, the clock of every stamp the controller sends
        (read here instead of a /clock subscription: at 100 Hz its callbacks cost the executor
        thread ~13 % of a core on this host, and the loop the GIL meanwhile)."""
        from builtin_interfaces.msg import Time
        return Time(sec=self._sim_stamp.sec, nanosec=self._sim_stamp.nanosec)

    def loop_statistics(self) -> dict:
        """Rates per wall-clock second (PID: commands since the first one; feedforward: updates
        per second of TRACKING), the answer latency (feedback taken -> command published) and
        the core's own tick time."""
        out = {}
        if self._first_cmd_wall is not None:
            span = time.monotonic() - self._first_cmd_wall
            out["pid_rate_hz"] = self.commands / span if span > 0 else 0.0
        if self.tracking_wall > 0:
            out["ff_rate_hz"] = self.ff_updates / self.tracking_wall
        for key, buf in (("answer", self.answer_us), ("core_tick", self.tick_us), ("ff_tick", self.ff_us)):
            a = np.array(buf)
            if len(a):
                out[f"{key}_p50_us"], out[f"{key}_p99_us"] = float(np.percentile(a, 50)), float(np.percentile(a, 99))
        out["foreign_feedback_ignored"] = self.foreign_feedback
        return out

    def _publish_diagnostics(self):
        c = self.core
        vals = {"state": c.state, "reason": c.reason, "mode": self.cfg.mode, "loop_mode": self.shell.loop_mode,
                "servo_link": "in_process" if self.in_process else "topics",
                "commands_published": self.commands, "feedback_received": self.fb_count,
                "commands_resent": self.resent,
                **{f"gains_{n}": " ".join(f"{k}={v:g}" for k, v in vars(g).items())
                   for n, g in zip(self.P.joint_names, self.core.cfg.gains)},
                "trajectories_accepted": c.accepted, "trajectories_rejected": c.rejected,
                "trajectories_aborted": c.aborted, "goals_reached": c.goals_reached, "goals_missed": c.goals_missed,
                "last_result": c.result or "",
                "fault_wall_time": self.fault_wall_time, "targets_superseded": self.superseded,
                "pid_integral_max_Nm": max(abs(x) for x in c.pid.integ), "model_mismatch": self._mismatch,
                "drives": self._drive_report.describe(), "drives_owned": self._drive_report.owned}
        vals.update(self.loop_statistics())
        level = 2 if c.state == FAULT else 0
        arr = self._DiagArray()
        arr.header.stamp = self._sim_time_msg()
        arr.status = [self.ros.diag_status("delta_control: controller", "controller", level,
                                           f"{c.state}: {c.reason}", vals)]
        self.diag_pub.publish(arr)

    # ------------------------------------------------------------ lifecycle
    def start(self):
        if self.in_process:
            from ..control.rt_loop import apply_interpreter_options
            from dataclasses import replace
            # the process's GIL hand-over and collector (the servo's loop thread runs this
            # controller's update; its own thread options are the servo's)
            apply_interpreter_options(replace(self.opts, gc_mode="default"))
            self.bus.start()
            self.bus.controller = self             # the servo's loop runs `cycle` from now on
            self._thread = None
            return
        self.drives.start()
        self._thread = threading.Thread(target=self._run, name="feedback-loop", daemon=True)
        self._thread.start()

    def alive(self) -> bool:
        if self.in_process:                        # the loop is the servo's (absent: nothing to die)
            servo = self.bus.servo
            return servo is None or servo.alive()
        return super().alive()

    def stop(self):
        if self.in_process:
            self._stop.set()
            if self.bus.controller is self:
                self.bus.controller = None
            time.sleep(0.002)                      # a cycle under way ends (a period is 0.2 ms)
            self.outbox.flush()                    # before the publishers go
            return
        super().stop()
        self.drives.stop()

    def side_nodes(self):
        return (self.rt_node,) if self.in_process else (self.rt_node, self.drives.node)

    def shutdown_report(self):
        self._publish_status()
        s = self.loop_statistics()
        self.log.info(f"stopped in {self.core.state}: {self.commands} commands published; "
                      + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items()))


def make_node(bus=None):
    """The lifecycle node (ros/lifecycle.py) whose worker is a ControllerNode (`bus`: the servo
    in this process, see ros/in_process.py; servo_link in_process needs it)."""
    from .lifecycle import ManagedNode

    def declare(node):
        d = declare_controller(node)
        if d.values["servo_link"] == "in_process" and bus is None:
            raise ParameterError("servo_link: in_process needs the servo in this process: run `ros2 run "
                                 "delta_control bringup` (a controller of its own reaches its servo over topics)")
        return d
    make = ControllerNode if bus is None else (lambda node, settings, shell: ControllerNode(node, settings, shell, bus))
    return ManagedNode("controller", declare, make, unique=True)


def main(argv=None) -> int:
    from .common import spin_node
    return spin_node("controller", make_node, argv)


if __name__ == "__main__":
    sys.exit(main())
