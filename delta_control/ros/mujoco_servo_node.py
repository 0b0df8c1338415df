"""``mujoco_servo``: the MuJoCo Delta robot behind simulated AC servo drives, as a ROS 2 node.

    ros2 run delta_control mujoco_servo --ros-args --params-file config/delta.yaml \\
        --params-file config/servo.yaml [-p mode:=lockstep]

Topics
  sub  /delta/servo/effort_command    std_msgs/Float64MultiArray  3 joint torques, N m
  pub  /delta/servo/joint_feedback    sensor_msgs/JointState      encoder position, drive velocity
                                                                  estimate, applied torque (rate Hz)
  pub  /delta/servo/platform_position geometry_msgs/PointStamped  true platform point (evaluation)
  pub  /clock                          rosgraph_msgs/Clock         lockstep: the sim owns time
  pub  /delta/servo/drive_state       diagnostic_msgs/DiagnosticStatus  latched, on every change: state
                                                                  (disabled|enabled|fault), fault reason,
                                                                  brake, owner node and GID
  pub  /diagnostics                    diagnostic_msgs/DiagnosticArray  drive state, faults, RTF
Lifecycle
  a managed node (ros/lifecycle.py): configure builds the sim and starts the loop (feedback and
  the clock run, drives disabled, brakes on); activate lets the drives be enabled; deactivate
  disables them (brakes); cleanup / shutdown stop the loop, brakes on.
Services (the controller's interface to its drives, like a drive bus's control word)
  /delta/servo/enable (std_srvs/SetBool)  true: torque on for the commands of ONE publisher (the one
                                          of node ``command_owner``, found in the ROS graph); the
                                          brakes release with its first command.  false: torque off, brakes
  /delta/servo/reset  (std_srvs/Trigger)  clear a latched fault (drives stay disabled)
Ownership
  While enabled, only the owner's commands are applied (the sender of each message is read from
  rmw's message info, see :mod:`wire`); others are rejected, counted and named in /diagnostics.
Modes
  realtime  physics paced by a 5 kHz deadline loop; the newest command is held between arrivals
            (like real drives).  Feedback is stamped with SIM time, the clock the controller
            follows.  A host stall pauses the sim (dropped periods, real-time factor in
            /diagnostics); max_catchup > 1 instead runs missed periods open loop on the held
            command, which at 7 m/s turns a 10 ms stall into centimetres.
  lockstep  one servo period per received command, answered by the new feedback: deterministic.
            While no command comes the state is republished (the controller then answers it
            again); a command sent before the newest state was published answers an older
            state and is dropped, so every state is stepped from exactly once.
"""
from __future__ import annotations

import collections
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..model.params import ParameterError
from ..shared.states import DriveState


@dataclass(frozen=True)
class ServoSettings:
    """The node's settings (the drives' are DriveConfig); from the parameter table."""
    mode: str
    rate: int                   # Hz
    period: float               # s
    platform_decimation: int    # periods per /delta/servo/platform_position
    publish_clock: bool
    clock_decimation: int       # periods per /clock
    diagnostics_period: float   # s
    republish_period: float     # s (wall), lockstep
    pace_to_commands: int       # periods
    pace_timeout: float         # s (wall)
    max_catchup: int            # periods
    command_latch_us: float
    command_owner: str
    feedback_decimation: int    # in process: periods per /delta/servo/joint_feedback
    samples_per_message: int    # in process: periods per /delta/servo/samples message
    in_process_max_catchup: int # periods


def declare_servo(node):
    """Declare every parameter from the table (sim/servo_params.py) and the robot's, and
    validate the whole (servo_settings_from): a DeclaredParams, or ParameterError naming the key."""
    from ..sim.servo_params import SERVO_PARAMS
    from . import common as ros
    P = ros.declare_robot(node)
    v = ros.declare_table(node, SERVO_PARAMS, P)
    servo_settings_from(P, v)
    return ros.DeclaredParams(P, v, SERVO_PARAMS)


def servo_settings_from(P, v: dict):
    """(DriveConfig, ServoSettings, LoopOptions) from validated parameter values: the one code
    path for start-up, configure and live changes.  Raises ParameterError."""
    from ..control.rt_loop import LoopOptions
    rate, ts = v["rate"], v["physics_timestep"]
    period = 1.0 / rate
    if abs(round(period / ts) * ts - period) > 1e-12:
        raise ParameterError(f"physics_timestep {ts} s must divide the servo period {period} s")
    if rate % v["in_process.samples_rate"]:
        raise ParameterError(f"in_process.samples_rate: {v['in_process.samples_rate']} Hz must divide the servo "
                             f"rate {rate} Hz (every period in exactly one message)")
    for k in ("platform_rate", "clock_rate", "in_process.feedback_rate"):
        if v[k] > rate:
            raise ParameterError(f"{k}: {v[k]} Hz is more than the servo rate {rate} Hz")
    drive = drive_config_from(P, v)
    opts = LoopOptions(spin_margin_us=v["loop.spin_margin_us"], fifo_spin_margin_us=v["loop.fifo_spin_margin_us"],
                       gc_mode=v["loop.gc_mode"], sched_fifo=v["loop.thread_priority"])
    cfg = ServoSettings(
        mode=v["mode"], rate=rate, period=period, platform_decimation=max(1, rate // v["platform_rate"]),
        publish_clock=v["publish_clock"], clock_decimation=max(1, rate // v["clock_rate"]),
        diagnostics_period=1.0 / v["diagnostics_rate"], republish_period=v["lockstep.republish_period"],
        pace_to_commands=v["pace_to_commands"], pace_timeout=v["pace_timeout"], max_catchup=v["max_catchup"],
        command_latch_us=v["command_latch_us"], command_owner=v["command_owner"],
        feedback_decimation=max(1, rate // v["in_process.feedback_rate"]),
        samples_per_message=rate // v["in_process.samples_rate"], in_process_max_catchup=v["in_process.max_catchup"])
    return drive, cfg, opts


def drive_config_from(P, v: dict):
    """The drives' DriveConfig from validated parameter values: the one code path for start-up
    and live changes.  Raises ParameterError."""
    from ..sim.servo_sim import DriveConfig
    if v["drive.torque_limit"] > P.drive_torque_limit:
        raise ParameterError(f"drive.torque_limit: {v['drive.torque_limit']} N m exceeds the drives' rating "
                             f"robot.drive_torque_limit {P.drive_torque_limit} N m (config/delta.yaml)")
    try:
        return DriveConfig(gear_ratio=P.gear_ratio,
                           **{k: v[f"drive.{k}"] for k in ("torque_limit", "current_lag", "transport_delay",
                                                            "encoder_counts", "velocity_filter", "viscous",
                                                            "coulomb", "command_timeout", "fault_action",
                                                            "overspeed", "brake_torque", "quick_stop_deceleration")})
    except ValueError as e:
        raise ParameterError(str(e)) from None


from .common import LoopNode


CMD_TOPIC = "/delta/servo/effort_command"
DRIVE_STATE_REPEAT = 0.5        # s (wall) between two publications of an unchanged drive state


class ServoNode(LoopNode):
    """Imperative shell around :class:`servo_sim.DeltaSim`; all sim access happens on the loop
    thread.  The servo's worker: from the lifecycle's configure to its cleanup (ros/lifecycle.py)."""

    def __init__(self, node, settings, lifecycle, bus=None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rcl_interfaces.msg import SetParametersResult
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import SetBool, Trigger

        from . import common as ros
        from ..sim.mjcf import SimSettings
        from ..sim.servo_sim import DeltaSim
        self.rclpy, self.ros = rclpy, ros
        self.node, self.settings, self.lifecycle = node, settings, lifecycle
        self.log = self.node.get_logger()
        self.P, v = settings.P, settings.values
        drive, self.cfg, self.opts = servo_settings_from(self.P, v)
        self.sim = DeltaSim(self.P, v["variant"], drive, period=self.cfg.period,
                            settings=SimSettings(timestep=v["physics_timestep"]))
        self.active = False                   # lifecycle active: the drives may be enabled
        # the hot path lives on a node no executor spins: polled from the loop thread
        self.rt_node = rclpy.create_node("_mujoco_servo_rt")
        lock = self.cfg.mode == "lockstep"
        from .wire import SenderTake
        self.cmd_sub = SenderTake(self.rt_node.create_subscription(
            Float64MultiArray, CMD_TOPIC, lambda _m: None, ros.HOT_SUB_LOCKSTEP if lock else ros.HOT_SUB_REALTIME,
            raw=True))
        from .wire import BlockingTake
        self._cmd_wait = BlockingTake(self.rt_node, self.cmd_sub.subscription)   # its wait (the latch)
        from diagnostic_msgs.msg import DiagnosticStatus
        self.drive_pub = self.rt_node.create_publisher(DiagnosticStatus, "/delta/servo/drive_state", ros.LATCHED_PUB)
        self.owner: bytes | None = None       # GID of the publisher whose commands the drives take
        self.owner_name = ""
        self.foreign = 0                      # commands from other publishers while owned (rejected)
        self.foreign_gids: dict = {}          # gid -> count
        self._drive_key = None                # last published (state, reason, brake, owner)
        self.closure_mm = 1e3 * self.sim.closure_error()     # the loop thread refreshes it
        self._closure_step = 0
        self._drive_pub_wall = 0.0
        self._waited_since_cmd = 0
        self._last_seen: dict = {}            # gid -> monotonic time of its newest command
        # freshness: which feedback does each command answer (by its DDS source timestamp)?
        # (index, wall ns) of each feedback published; the index is the sync cycle (realtime: the
        # report comes first in its cycle) or the step that produced it (lockstep: after the step)
        self._rt = self.cfg.mode == "realtime"
        self._fb_sent = collections.deque(maxlen=256)
        self.periods = 0
        self.fresh_periods = 0                # periods whose new command answers the previous feedback
        self.cmd_lag = collections.deque(maxlen=20000)    # periods from the answered feedback to its use
        self._fresh_cmd = False
        self._latch_ns = int(self.cfg.command_latch_us * 1e3)
        self.stale_commands = 0               # lockstep: commands that answered an older state (dropped)
        self.fb_pub = self.rt_node.create_publisher(JointState, "/delta/servo/joint_feedback", ros.HOT_PUB)
        self.plat_pub = self.rt_node.create_publisher(PointStamped, "/delta/servo/platform_position", ros.STATE)
        self.clock_pub = self.rt_node.create_publisher(Clock, "/clock", ros.STATE) if self.cfg.publish_clock else None
        self.diag_pub = self.node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # the drive bus's control word: served by a thread of its own that reads each request's client
        # (rmw's request header, wire.ServiceTake), so that only the commanding process enables or resets
        from .wire import ServiceTake
        self._services = (
            (ServiceTake(self.rt_node.create_service(SetBool, "/delta/servo/enable", lambda _q, r: r)), self._srv_enable),
            (ServiceTake(self.rt_node.create_service(Trigger, "/delta/servo/reset", lambda _q, r: r)), self._srv_reset))
        self.refused_requests = 0
        ros.steady_timer(self.node, self.cfg.diagnostics_period, self._publish_diagnostics)
        self._SetParametersResult = SetParametersResult
        self._msgs = (JointState, PointStamped, Clock, DiagnosticArray)
        self.ops: queue.Queue = queue.Queue()
        from .wire import JointStateLayout, publisher_gid
        self.fb_layout = JointStateLayout(self.P.joint_names)     # feedback goes out as bytes
        self._fb_gid_hex = publisher_gid(self.fb_pub).hex()       # the controller takes feedback from it only
        self.plat_msg = PointStamped()
        self.plat_msg.header.frame_id = "delta_base"
        from .wire import StampedVector3Layout
        self._plat_layout = StampedVector3Layout(PointStamped, "delta_base")
        self.clock_msg = Clock()
        self.published = 0
        self.published_commanded = 0      # feedback published after the first owner command was sent
        self._first_cmd_sent = False
        self.commands = 0
        self.skipped_prev = 0
        self.wall0 = time.monotonic()
        self.sim_t0 = 0.0
        self._last_reject_logged = 0.0
        self._stop = threading.Event()
        self.loop = None
        self._t0_ns = None
        self._period_ns = int(round(self.cfg.period * 1e9))
        self.catchup_periods = 0          # periods run late to keep sim time = wall time
        self.dropped_periods = 0          # periods dropped from sim time (stall > max_catchup)
        self.fault_wall_time = 0.0        # wall time the drives faulted (measured detection times)
        self.last_cmd_step = 0
        self.waited_periods = 0           # pace_to_commands: periods the sim waited for a command
        # the controller in this process (bringup): the loop runs its update every period, and
        # what observers see leaves through the outbox (published off the loop thread)
        self.bus = bus
        self.composed = None
        self.bus_report = None
        self._bus_key = None
        if bus is not None:
            from .in_process import ComposedCycle
            self.outbox = bus.outbox
            self.samples_pub = self.rt_node.create_publisher(Float64MultiArray, "/delta/servo/samples", ros.STATE)
            self.composed = ComposedCycle(self)
            self.update_bus_report()
        self.log.info(f"mujoco_servo: {self.cfg.mode} at {self.cfg.rate} Hz, variant "
                      f"{self.sim.mj.variant}, {self.sim.substeps} physics substeps, drives {self.sim.drives.state}"
                      + ("; the controller in this process runs in its loop (in process)" if bus is not None else ""))

    # ------------------------------------------------------------ the controller in this process (loop thread)
    def update_bus_report(self) -> None:
        """The drives' report for the controller in this process (a new object on every change)."""
        dr = self.sim.drives
        key = (dr.state, dr.fault_reason, dr.brake_engaged, self.owner)
        if key != self._bus_key:
            from .in_process import drive_report
            self._bus_key = key
            self.bus_report = drive_report(dr, self.owner)

    def bus_enable(self, name: str):
        """The controller in this process enables the drives for itself (loop thread)."""
        from .in_process import IN_PROCESS_OWNER
        if not self.active:
            return False, (f"{self.node.get_fully_qualified_name()} is not active (lifecycle state inactive): "
                           "activate it before enabling the drives")
        if self.sim.drives.state == DriveState.FAULT:
            return False, f"drives faulted ({self.sim.drives.fault_reason}): reset first"
        r = self._enable_for(IN_PROCESS_OWNER, name)
        self.update_bus_report()
        return r

    def bus_disable(self):
        r = self._disable()
        self.update_bus_report()
        return r

    def bus_reset(self):
        r = self._reset()
        self.update_bus_report()
        return r

    def note_rejected(self) -> None:
        now = time.monotonic()
        if now - self._last_reject_logged > 1.0:
            self._last_reject_logged = now
            self.log.warn(f"rejected effort command ({self.sim.drives.rejected} so far): "
                          f"{self.sim.drives.last_reject}; holding the last valid command")

    def observe(self, fb, force: bool = False) -> None:
        """In process: what observers see of one period, handed to the outbox (decimated)."""
        steps, cfg, box = self.sim.steps, self.cfg, self.outbox
        if not (force or steps % cfg.feedback_decimation == 0 or steps % cfg.platform_decimation == 0
                or steps % cfg.clock_decimation == 0):
            return
        s = int(round(fb.t * 1e9))
        sec, nsec = s // 1_000_000_000, s % 1_000_000_000
        if force or steps % cfg.feedback_decimation == 0:
            box.put(self.fb_pub, self.fb_layout.encode(sec, nsec, fb.position, fb.velocity, fb.effort))
            self.published += 1
        if self.clock_pub is not None and steps % cfg.clock_decimation == 0:
            c = self._msgs[2]()
            c.clock.sec, c.clock.nanosec = sec, nsec
            box.put(self.clock_pub, c)
        if steps % cfg.platform_decimation == 0:
            x, y, z = self.sim.platform_position()
            box.put(self.plat_pub, self._plat_layout.encode(sec, nsec, float(x), float(y), float(z)))

    def _drain_foreign(self) -> None:
        """In process the drives take commands from the controller here only: effort commands
        that arrive over DDS are never applied; while owned they are counted and named."""
        while True:
            m = self.cmd_sub.take()
            if m is None:
                return
            gid = m[1]
            self._last_seen[gid] = time.monotonic()
            if self.owner is not None:
                self.foreign += 1
                self.foreign_gids[gid] = self.foreign_gids.get(gid, 0) + 1

    def _tick_composed(self, start_ns):
        """Realtime, the controller in this process: the missed periods of a stall (up to
        in_process.max_catchup) run back to back, each a full closed-loop cycle."""
        self._drain_ops()
        self.update_bus_report()
        if self.periods % 5 == 0:
            self._drain_foreign()
        if self._t0_ns is None:
            self._t0_ns = start_ns - self.sim.steps * self._period_ns
        due = (start_ns - self._t0_ns) // self._period_ns - self.sim.steps
        lim = self.cfg.in_process_max_catchup
        if due > lim:
            drop = due - lim
            self._t0_ns += drop * self._period_ns
            self.dropped_periods += drop
            due = lim
        if due > 1:
            self.catchup_periods += due - 1
        cycle = self.composed.one_period
        for _ in range(max(1, int(due))):
            cycle()
        self.periods += 1
        self._publish_drive_state()

    def _run_lockstep_composed(self):
        """Lockstep, the controller in this process: one period per command, as fast as the host
        runs; while nobody commands, time stands still (the state is shown every
        lockstep.republish_period)."""
        last_pub = 0.0
        one = self.composed.one_period
        while not self._stop.is_set():
            self._drain_ops()
            self.update_bus_report()
            self._drain_foreign()
            if one(lockstep=True):
                self._publish_drive_state()
                continue
            self._publish_drive_state()
            now = time.monotonic()
            if now - last_pub > self.cfg.republish_period:
                self.observe(self.sim.feedback(), force=True)
                last_pub = now
            time.sleep(0.001)

    # ------------------------------------------------------------ loop-thread operations
    def _find_owner(self, wait: float = 5.0, live: float = 0.5):
        """(gid, name) of the publisher that the drives will take commands from, or (None, why):
        a publisher of the command topic on node ``command_owner`` (ROS graph) whose commands
        arrived within the last ``live`` seconds (a controller asks for enable while it already
        commands its hold torque; a crashed one can linger in the graph until its DDS lease ends).
        Node names reach the graph after the endpoints: wait for them, bounded."""
        want = self.cfg.command_owner
        t_end = time.monotonic() + wait
        while True:
            infos = self.node.get_publishers_info_by_topic(CMD_TOPIC)
            names = [self.ros.fq_name(i) for i in infos]
            now = time.monotonic()
            cands = [bytes(i.endpoint_gid) for i, n in zip(infos, names) if n == want]
            alive = [g for g in cands if now - self._last_seen.get(g, -1e9) < live]
            if len(alive) == 1 or time.monotonic() > t_end:
                break
            time.sleep(0.05)
        if len(alive) == 1:
            return alive[0], want
        if len(alive) > 1:
            return None, (f"{len(alive)} publishers of {CMD_TOPIC} from nodes named {want} are commanding: is a "
                          "second controller running? Not enabling for either")
        return None, (f"no commands from a publisher of node {want} (command_owner) within {live} s; publishers "
                      f"of {CMD_TOPIC}: {names or 'none'}")

    def _enable_for(self, gid, name):
        if self.sim.drives.state == DriveState.ENABLED:
            if gid != self.owner:
                return False, f"already enabled for another publisher ({self.owner_name})"
            return True, "already enabled"
        ok, msg = self.sim.enable()
        if ok:
            self.owner, self.owner_name = gid, name
            self._waited_since_cmd = 0
            msg = f"{msg}; commands taken from {name} only"
        return ok, msg

    def _disable(self):
        r = self.sim.disable()
        if self.sim.drives.state != DriveState.FAULT:
            self.owner, self.owner_name = None, ""
        return r

    def _reset(self):
        r = self.sim.reset()
        if self.sim.drives.state == DriveState.DISABLED:
            self.owner, self.owner_name = None, ""
        return r

    def _serve_requests(self):
        """The services' thread: block on both (rcl wait set, GIL released), answer each request."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        ctx = self.rt_node.context
        ws = _rclpy.WaitSet(0, 0, 0, 0, len(self._services), 0, ctx.handle)
        while not self._stop.is_set():
            try:
                with ctx.handle:
                    ws.clear_entities()
                    for take, _h in self._services:
                        with take.service.handle:
                            ws.add_service(take.service.handle)
                    ws.wait(int(0.1 * 1e9))
                for take, handler in self._services:
                    r = take.take()
                    if r is not None:
                        value, guid, rid = r
                        ok, msg = handler(bool(value), guid)
                        take.respond(rid, ok, msg)
            except Exception as e:            # the context going away at exit
                if not self._stop.is_set() and self.rclpy.ok():
                    self.log.error(f"drive services: {type(e).__name__}: {e}")
                return

    def _from_owner(self, guid: bytes, what: str) -> str:
        """'' if the request comes from the process (DDS participant) of the command publisher
        the drives take commands from (or, unowned, of a publisher on node command_owner)."""
        from .wire import same_participant
        infos = self.node.get_publishers_info_by_topic(CMD_TOPIC)
        owners = [bytes(i.endpoint_gid) for i in infos if self.ros.fq_name(i) == self.cfg.command_owner]
        if self.owner is not None and self.owner in owners:
            owners = [self.owner]              # the owner is still there: only its process
        if any(same_participant(guid, g) for g in owners):
            return ""
        self.refused_requests += 1
        return (f"{what} refused: the request does not come from the process of {self.cfg.command_owner}'s command "
                f"publisher (client {guid.hex()}); only the controller that commands the drives may {what} them")

    def _srv_enable(self, on: bool, guid: bytes):
        if on and self.bus is not None:
            self.refused_requests += 1
            ok, msg = False, ("enable refused: these drives are commanded by the controller in their own process "
                              "(bringup); activate /controller to enable them")
        elif on and not self.active:
            ok, msg = False, (f"{self.node.get_fully_qualified_name()} is not active (lifecycle state inactive): "
                              "activate it before enabling the drives")
        elif on:
            gid, name = self._find_owner() if self.sim.drives.state != DriveState.FAULT else (None, None)
            from .wire import same_participant
            if name is None:
                ok, msg = False, f"drives faulted ({self.sim.drives.fault_reason}): reset first"
            elif gid is None:
                ok, msg = False, name
            elif not same_participant(guid, gid):
                self.refused_requests += 1
                ok, msg = False, (f"enable refused: the request does not come from the process of {name}'s command "
                                  f"publisher (client {guid.hex()}); only the controller that commands the drives "
                                  "may enable them")
            else:
                ok, msg = self._run_op(lambda: self._enable_for(gid, name))
        else:                                  # a stop: anyone may ask for it (a quick stop, then the brakes)
            ok, msg = self._run_op(self._disable)
        if ok:       # rclpy binds a severity to each call site: one call per severity
            self.log.info(f"enable({on}): {msg}")
        else:
            self.log.warn(f"enable({on}) refused: {msg}")
        return ok, msg

    def _srv_reset(self, _value: bool, guid: bytes):
        if self.bus is not None:
            self.refused_requests += 1
            why = ("reset refused: these drives are commanded by the controller in their own process (bringup); "
                   "activate /controller to reset them")
        else:
            why = self._from_owner(guid, "reset")
        ok, msg = (False, why) if why else self._run_op(self._reset)
        self.log.info(f"reset: {msg}")
        return ok, msg

    def on_params(self, params):
        """Live parameters: robot.payload (the load the arm carries) and the drive settings a
        drive takes at run time (torque limit, watchdog, fault action, friction).  Validated by
        the same code as at start-up, applied on the loop thread between two periods; the others
        are read-only (rclpy refuses them before this is called)."""
        try:
            values, P = self.settings.proposed(params)
            drive = drive_config_from(self.P, values)
        except ValueError as e:                             # ParameterError is one
            return self._SetParametersResult(successful=False, reason=str(e))
        payload = None if P is self.settings.P else P.payload

        def apply():
            try:
                self.sim.reconfigure_drives(drive)
            except ValueError as e:
                return str(e)
            if payload is not None:
                self.sim.set_payload(payload)
            return ""
        r = self._run_op(apply)
        if isinstance(r, tuple) or r:
            return self._SetParametersResult(successful=False, reason=r[1] if isinstance(r, tuple) else r)
        self.settings.take(values, P)
        self.log.info("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return self._SetParametersResult(successful=True)

    # ------------------------------------------------------------ I/O
    def _take_command(self):
        """The next command from the owner (bytes) or None; other senders' are counted and dropped
        while the drives are owned.  Unowned (disabled) drives apply nothing, whoever sends."""
        while True:
            m = self.cmd_sub.take()
            if m is None:
                return None
            data, gid = m
            self._last_seen[gid] = time.monotonic()
            if self.owner is None or gid == self.owner:
                sent = self.cmd_sub.source_timestamp_ns
                if not self._first_cmd_sent:
                    # count from the command's send time, as a recording of both topics does
                    self._first_cmd_sent = True
                    self.published_commanded = sum(1 for _s, wall, _k in self._fb_sent if wall >= sent)
                self._note_lag(sent)
                return data
            self.foreign += 1
            self.foreign_gids[gid] = self.foreign_gids.get(gid, 0) + 1

    def _note_lag(self, sent_ns: int) -> None:
        """Lag in periods between the feedback a command answers (the newest one published before
        the command was sent) and the period that applies it; 1 = answers the previous period."""
        # realtime: feedback is indexed by the sync cycle that published it; lockstep: by the step
        # that produced it (the command for it is applied before the next step)
        now = self.periods if self._rt else self.sim.steps + 1
        for step, wall, sim_step in reversed(self._fb_sent):      # newest first: usually 1-3 looks
            if wall <= sent_ns:
                lag = now - step
                self.cmd_lag.append(lag)
                self._fresh_cmd = lag <= 1
                return

    def _take_latest_command(self):
        last = None
        while True:
            m = self._take_command()
            if m is None:
                return last
            last = m

    def _publish_drive_state(self) -> None:
        """Latched drive state, published on every change and again every DRIVE_STATE_REPEAT s
        (loop thread): a drive bus's status word is cyclic, and a latched sample that DDS did
        not deliver (seen: a new servo's first state to a reader that had matched a killed one)
        must not leave a controller with an old one."""
        dr = self.sim.drives
        if self.sim.steps - self._closure_step >= 1000:
            # read on the loop thread: the executor thread reading MuJoCo's arrays while mj_step
            # runs (it releases the GIL) saw them mid-update
            self._closure_step = self.sim.steps
            self.closure_mm = 1e3 * self.sim.closure_error()
        key = (dr.state, dr.fault_reason, dr.brake_engaged, dr.stopping, self.owner)
        now = time.monotonic()
        if key == self._drive_key and now - self._drive_pub_wall < DRIVE_STATE_REPEAT:
            return
        self._drive_pub_wall = now
        if dr.state == DriveState.FAULT and (self._drive_key is None or self._drive_key[:2] != key[:2]):
            self.log.error(f"drives fault: {dr.fault_reason}; " + ("quick stop, then the brakes" if dr.stopping else
                                                                   "brakes engaged" if dr.brake_engaged else "coasting"))
        self._drive_key = key
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        st = DiagnosticStatus()
        st.level = DiagnosticStatus.ERROR if dr.state == DriveState.FAULT else DiagnosticStatus.OK
        st.name, st.hardware_id = "delta_control: servo drives", "mujoco_servo"
        st.message = f"drives {dr.state}" + (f": {dr.fault_reason}" if dr.fault_reason else "")
        vals = {"state": dr.state, "fault_reason": dr.fault_reason, "brake_engaged": str(dr.brake_engaged),
                "quick_stop": str(dr.stopping),
                "owner_node": self.owner_name, "owner_gid": self.owner.hex() if self.owner else "",
                "feedback_gid": self._fb_gid_hex,
                "sim_time_s": f"{self.sim.t:.6f}"}
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        if self.bus is not None:
            self.outbox.put(self.drive_pub, st)
        else:
            self.drive_pub.publish(st)

    def _apply(self, data) -> None:
        from .wire import decode_float64_array
        try:
            values = decode_float64_array(data)
        except Exception as e:                 # undecodable bytes: rejected like any bad command
            values = f"undecodable message ({type(e).__name__})"
        self._waited_since_cmd = 0
        if self.sim.drives.stopping:           # the drives stop on their own: nothing to apply
            return
        ok = self.sim.command(values)
        self.commands += 1
        self.last_cmd_step = self.sim.steps
        if not ok:
            now = time.monotonic()
            if now - self._last_reject_logged > 1.0:
                self._last_reject_logged = now
                self.log.warn(f"rejected effort command ({self.sim.drives.rejected} so far): "
                              f"{self.sim.drives.last_reject}; holding the last valid command")

    def _publish(self, fb, stamp_sim: bool = True):
        """Feedback as bytes, stamped with sim time (the clock of the whole system)."""
        s = int(round(fb.t * 1e9))
        sec, nsec = s // 1_000_000_000, s % 1_000_000_000
        data = self.fb_layout.encode(sec, nsec, fb.position, fb.velocity, fb.effort)
        # the time BEFORE the publish: an answer can be sent before publish() has returned
        self._fb_sent.append((self.periods if self._rt else self.sim.steps, time.time_ns(), self.sim.steps))
        self.fb_pub.publish(data)
        self.published += 1
        if self._first_cmd_sent:
            self.published_commanded += 1
        steps = self.sim.steps
        if self.clock_pub is not None and steps % self.cfg.clock_decimation == 0:
            self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = sec, nsec
            self.clock_pub.publish(self.clock_msg)
        if steps % self.cfg.platform_decimation == 0:
            pm = self.plat_msg
            pm.header.stamp.sec, pm.header.stamp.nanosec = sec, nsec
            x, y, z = self.sim.platform_position()
            pm.point.x, pm.point.y, pm.point.z = float(x), float(y), float(z)
            self.plat_pub.publish(pm)

    def _tick_realtime(self, start_ns):
        """One sync cycle, in the order of a drive bus: at the deadline the drives report the
        state sampled now (the result of the last period's step), then latch the newest command
        (the answer to the previous cycle's report, waited for up to command_latch_us) and run
        the period with it.  So the controller has a whole period to answer, and its command acts
        one period after the state it answers was sampled (lockstep has no such delay).
        Physics follows the wall clock like a real robot: after a host stall the sim runs the
        missed periods (up to max_catchup, holding the newest command as drives do); a longer
        stall is dropped from sim time and counted."""
        self._drain_ops()
        self._publish(self.sim.feedback(), stamp_sim=True)
        self._fresh_cmd = False
        msg = self._take_latest_command()
        latch = self._latch_ns
        if latch and not self._fresh_cmd and self.owner is not None:
            # the command latch: wait (blocking, GIL released, bounded) for the answer to the last
            # feedback, as a drive bus latches its outputs at a shifted point of the cycle
            t_end = start_ns + latch
            while True:
                left = t_end - time.perf_counter_ns()
                if left <= 0 or not self._cmd_wait.wait(left * 1e-9):
                    break
                m = self._take_latest_command()
                if m is not None:
                    msg = m
                    if self._fresh_cmd:
                        break
        if msg is not None:
            self._apply(msg)
        self.periods += 1
        self.fresh_periods += self._fresh_cmd
        if self._t0_ns is None:
            self._t0_ns = start_ns - self.sim.steps * self._period_ns
        due = (start_ns - self._t0_ns) // self._period_ns - self.sim.steps
        if due > self.cfg.max_catchup:
            drop = due - self.cfg.max_catchup
            self._t0_ns += drop * self._period_ns
            self.dropped_periods += drop
            due = self.cfg.max_catchup
        if due > 1:
            self.catchup_periods += due - 1
        pace = self.cfg.pace_to_commands
        if pace and self.sim.drives.state == DriveState.ENABLED and self.sim.steps - self.last_cmd_step >= pace:
            # the controller is behind (host stall): sim time waits for it instead of the robot
            # running on the held command; counted, and the same state is repeated
            self._t0_ns += self._period_ns
            self.waited_periods += 1
            # a wall-time watchdog while paced: pacing never disables the drives' watchdog
            self._waited_since_cmd += 1
            timeout = self.cfg.pace_timeout
            waited = self._waited_since_cmd * self.cfg.period
            if waited > timeout + 1e-12:
                self.sim.trip(f"command timeout: no valid command for {1e3 * waited:.1f} ms of wall time "
                              f"(pace_timeout {1e3 * timeout:.1f} ms, counted while paced)")
                self.fault_wall_time = time.time()
            self._publish_drive_state()
            return
        was = self.sim.drives.state
        fb = self.sim.step(max(1, int(due)))
        if fb.state == DriveState.FAULT and was != DriveState.FAULT:
            self.fault_wall_time = time.time()
        self._publish_drive_state()

    def _run_lockstep(self):
        """Advance one period per command; republish the state while no command comes."""
        sim = self.sim
        self._publish(sim.feedback(), stamp_sim=True)
        self._publish_drive_state()
        last_pub = time.monotonic()
        while not self._stop.is_set():
            self._drain_ops()
            self._publish_drive_state()
            msg = self._take_command()
            if msg is not None and self._fb_sent and self.cmd_sub.source_timestamp_ns < self._fb_sent[-1][1]:
                self.stale_commands += 1        # sent before the newest state: it answers an older one
                continue
            if msg is None and sim.drives.stopping:
                # a quick stop is the drives' own motion: it runs without commands
                self._publish(sim.step(), stamp_sim=True)
                self._publish_drive_state()
                last_pub = time.monotonic()
                continue
            if msg is None:
                now = time.monotonic()
                if now - last_pub > self.cfg.republish_period:
                    self._publish(sim.feedback(), stamp_sim=True)
                    last_pub = now
                time.sleep(20e-6)
                continue
            self._apply(msg)
            self._publish(sim.step(), stamp_sim=True)
            self._publish_drive_state()
            last_pub = time.monotonic()

    # ------------------------------------------------------------ diagnostics
    def _foreign_names(self) -> str:
        """'node (count)' for every foreign sender seen, named from the ROS graph."""
        if not self.foreign_gids:
            return ""
        names = {bytes(i.endpoint_gid): self.ros.fq_name(i) for i in self.node.get_publishers_info_by_topic(CMD_TOPIC)}
        return ", ".join(f"{names.get(g, 'gone, gid ' + g.hex())} ({n})" for g, n in dict(self.foreign_gids).items())

    def _publish_diagnostics(self):
        DiagnosticArray = self._msgs[3]
        sim, dr = self.sim, self.sim.drives
        wall = time.monotonic() - self.wall0
        vals = {"state": dr.state, "fault_reason": dr.fault_reason, "sim_time_s": sim.t,
                "real_time_factor": sim.t / wall if wall > 0 else 0.0, "feedback_published": self.published,
                "commands_received": self.commands, "commands_accepted": dr.accepted,
                "commands_rejected": dr.rejected, "last_rejection": dr.last_reject,
                "torque_saturations": dr.saturated, "closure_error_mm": self.closure_mm,
                "catchup_periods": self.catchup_periods, "dropped_periods": self.dropped_periods,
                "fault_wall_time": self.fault_wall_time, "waited_for_controller_periods": self.waited_periods,
                "brake_engaged": dr.brake_engaged, "mode": self.cfg.mode,
                "command_owner": self.owner_name, "foreign_commands_rejected": self.foreign,
                "fresh_periods_pct": 100.0 * self.fresh_periods / max(1, self.periods),
                "command_lag_p50_periods": float(np.percentile(self.cmd_lag, 50)) if self.cmd_lag else math.nan,
                "command_lag_p99_periods": float(np.percentile(self.cmd_lag, 99)) if self.cmd_lag else math.nan,
                "loop_cycles": self.periods, "wall_time_s": wall, "stale_commands_dropped": self.stale_commands,
                "foreign_publishers": self._foreign_names(), "refused_requests": self.refused_requests}
        c = self.composed
        if c is not None:                      # the controller in this process
            vals.update({"in_process": True, "fresh_periods_pct": 100.0 * c.answered / max(1, c.enabled_cycles),
                         "answered_periods": c.answered, "enabled_periods": c.enabled_cycles,
                         "loop_cycles": c.cycles, "samples_recorded_periods": c.samples,
                         "samples_messages": c.samples_messages,
                         "loop_publish_us_per_period": c.publish_ns / 1e3 / max(1, c.cycles),
                         "outbox_published": self.outbox.published, "outbox_dropped": self.outbox.dropped,
                         "outbox_backlog": self.outbox.backlog})
        if self.loop is not None:
            while self.loop.notes:             # what the loop thread could not set up (e.g. SCHED_FIFO)
                self.log.warn(f"servo loop: {self.loop.notes.pop(0)}")
            st = self.loop.stats.summary()
            vals.update({f"loop_{k}": v for k, v in st.items()})
        level = 2 if dr.state == DriveState.FAULT else (1 if dr.rejected or self.foreign else 0)
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [self.ros.diag_status("delta_control: servo drives", "mujoco_servo", level,
                                           f"drives {dr.state}" + (f": {dr.fault_reason}" if dr.fault_reason else ""),
                                           vals)]
        self.diag_pub.publish(arr)

    # ------------------------------------------------------------ lifecycle
    def start(self):
        self._service_thread = threading.Thread(target=self._serve_requests, name="drive-services", daemon=True)
        self._service_thread.start()
        from ..control.rt_loop import DeadlineLoop
        composed = self.bus is not None
        if composed:
            # the publishing thread under the loop and above a recorder (when the loop is FIFO)
            prio = self.opts.sched_fifo if self.cfg.mode == "realtime" else 0
            self.bus.start(priority=max(1, prio - 10) if prio > 0 else 0)
            self.bus.servo = self
        if self.cfg.mode == "realtime":
            tick = self._tick_composed if composed else self._tick_realtime
            self.loop = DeadlineLoop(self.cfg.period, tick, self.opts, name="servo-loop").start()
            self._thread = self.loop.thread
        else:
            self._thread = threading.Thread(target=self._run_lockstep_composed if composed else self._run_lockstep,
                                            name="servo-lockstep", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------ lifecycle (executor thread)
    def activate(self) -> tuple[bool, str]:
        self.active = True
        return True, f"the drives may be enabled (by {self.cfg.command_owner}); drives {self.sim.drives.state}"

    def deactivate(self) -> str:
        self.active = False
        r = self._run_op(self._disable)
        return f"drives disabled, brakes on ({r[1]})"

    def prepare_exit(self) -> None:
        """Every exit path: the drives off, brakes on - after their quick stop (bounded)."""
        self.active = False
        if self.alive():
            self._run_op(self._disable, timeout=0.5)
            t_end = time.monotonic() + 1.0
            while self.sim.drives.stopping and self.alive() and time.monotonic() < t_end:
                time.sleep(0.002)

    def side_nodes(self):
        return (self.rt_node,)

    def stop(self):
        super().stop()
        self._service_thread.join(1.0)
        if self.bus is not None:
            if self.bus.servo is self:
                self.bus.servo = None
            self.composed.flush_partial()          # the loop has stopped: the last periods too
            self.outbox.flush()                    # before the publishers go

    def shutdown_report(self):
        if self.composed is not None:
            c, box = self.composed, self.outbox
            n = box.published_by.get(self.samples_pub, 0)
            if c.first_cmd_t is not None:           # what a recorder started with the run can have
                after = self.sim.steps - int(round(c.first_cmd_t / self.cfg.period))
                self.log.info(f"in process: {after} periods from the first command at {c.first_cmd_t:.4f} s")
            self.log.info(f"in process: {n} samples messages published ({n * c.batch.n} periods) of "
                          f"{c.samples_messages} handed over; outbox dropped {box.dropped}; {c.cycles} cycles, "
                          f"{c.answered} of {c.enabled_cycles} enabled periods answered; loop publish cost "
                          f"{c.publish_ns / 1e3 / max(1, c.cycles):.1f} us per period")
        self.log.info(f"stopped: {self.published} feedback messages published "
                      f"({self.published_commanded} after the first command), "
                      f"{self.sim.drives.rejected} commands rejected, sim time {self.sim.t:.3f} s")


def make_node(bus=None):
    """The lifecycle node (ros/lifecycle.py) whose worker is a ServoNode (`bus`: the controller
    in this process, see ros/in_process.py)."""
    from .lifecycle import ManagedNode
    make = ServoNode if bus is None else (lambda node, settings, shell: ServoNode(node, settings, shell, bus))
    return ManagedNode("mujoco_servo", declare_servo, make,
                       {"automatically_declare_parameters_from_overrides": False})


def main(argv=None) -> int:
    from .common import spin_node
    return spin_node("mujoco_servo", make_node, argv)


if __name__ == "__main__":
    sys.exit(main())
