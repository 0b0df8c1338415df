"""``mujoco_servo``: the MuJoCo Delta robot behind simulated AC servo drives, as a ROS 2 node.

    ros2 run delta_control mujoco_servo --ros-args --params-file config/delta.yaml \\
        --params-file config/servo.yaml [-p mujoco_servo:mode:=lockstep]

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
  a managed node (ros/plumbing/lifecycle.py): configure builds the sim and starts the loop (feedback and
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

import sys
import threading
import time
from dataclasses import dataclass

from ...model.params import ParameterError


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
    from ...sim.servo_params import SERVO_PARAMS
    from ..plumbing import params
    from ..plumbing import qos
    from ..plumbing import rclpy_tools
    P = params.declare_robot(node)
    v = params.declare_table(node, SERVO_PARAMS, P)
    servo_settings_from(P, v)
    return params.DeclaredParams(P, v, SERVO_PARAMS)


def servo_settings_from(P, v: dict):
    """(DriveConfig, ServoSettings, LoopOptions) from validated parameter values: the one code
    path for start-up, configure and live changes.  Raises ParameterError."""
    from ...control.rt_loop import LoopOptions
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
    from ...sim.servo_sim import DriveConfig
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


class LoopNode:
    """The servo worker's real-time thread that owns the sim, and the queue through which other
    threads run work on it (transitions, services, parameter changes).

    The subclass sets ``self.node`` (the lifecycle node, spun), ``self.ops`` (rt_loop.OpQueue),
    ``self.loop`` (DeadlineLoop or None), ``self._thread``, ``self._stop``, and lists the nodes
    it creates itself in ``side_nodes()`` (destroyed at cleanup)."""

    def prepare_exit(self) -> None:
        """Make the hardware safe before the node goes quiet (override)."""

    def run_op(self, fn, timeout: float = 2.0):
        """Run fn on the loop thread between two ticks and return its result."""
        import threading
        done, box = threading.Event(), {}

        def op():
            box["r"] = fn()
            done.set()
        self.ops.put(op)
        if not done.wait(timeout):
            return False, f"{self.node.get_name()} loop did not answer within {timeout} s"
        return box["r"]

    def drain_ops(self) -> None:
        # empty() first: no exception raised and caught on every 5 kHz tick
        while not self.ops.empty():
            self.ops.get_nowait()()

    def stop(self) -> None:
        self._stop.set()
        if self.loop is not None:
            self.loop.stop()
        if self._thread is not None:
            self._thread.join(1.0)

    def alive(self) -> bool:
        t = self._thread                      # (None until start(): not started is not dead)
        return t is None or t.is_alive()

    def loop_error(self):
        return None if self.loop is None else self.loop.error


OWNER_STOP_WAIT = 0.6        # s (wall) the servo leaves its drives to their controller at exit


class ServoNode(LoopNode):
    """The servo's worker, from the lifecycle's configure to its cleanup (ros/plumbing/lifecycle.py): the
    sim (:class:`servo_sim.DeltaSim`, touched on the loop thread only), its publishers and
    counters, and the parts - Ownership and DriveServices (servo_ownership.py), ServoReporter
    (servo_reporter.py), the loop body: ServoTopicLoop (servo_topic_loop.py) or, with the
    controller in this process, ComposedCycle (in_process.py)."""

    def __init__(self, node, settings, lifecycle, bus=None):
        import rclpy
        from geometry_msgs.msg import PointStamped
        from rcl_interfaces.msg import SetParametersResult
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        from ..plumbing import params
        from ..plumbing import qos

        from ..plumbing import rclpy_tools
        from ..plumbing import names
        from ...sim.mjcf import SimSettings
        from ...sim.servo_sim import DeltaSim
        from .ownership import DriveServices, Ownership
        from .reporter import ServoReporter
        from .topic_loop import ServoTopicLoop
        from ..plumbing.wire import JointStateLayout, StampedVector3Layout
        self.rclpy = rclpy
        self.node, self.settings = node, settings
        self.log = node.get_logger()
        self.P, v = settings.P, settings.values
        drive, cfg, self.opts = servo_settings_from(self.P, v)
        from dataclasses import replace
        self.cfg = replace(cfg, command_owner=names.node_name(node, cfg.command_owner))   # relative: this namespace
        self.sim = DeltaSim(self.P, v["variant"], drive, period=self.cfg.period,
                            settings=SimSettings(timestep=v["physics_timestep"]))
        if self.sim.step_note:
            self.log.info(f"physics: {self.sim.step_note}")
        self.active = False                   # lifecycle active: the drives may be enabled
        # the hot path lives on a node no executor spins: polled from the loop thread
        self.rt_node = rclpy_tools.side_node(node, "_mujoco_servo_rt")
        self.fb_pub = self.rt_node.create_publisher(JointState, names.FEEDBACK, qos.HOT_PUB)
        self.plat_pub = self.rt_node.create_publisher(PointStamped, names.PLATFORM_POSITION, qos.STATE)
        self.clock_pub = self.rt_node.create_publisher(Clock, names.CLOCK, qos.STATE) if self.cfg.publish_clock else None
        self.fb_layout = JointStateLayout(self.P.joint_names)     # feedback goes out as bytes
        self.plat_layout = StampedVector3Layout(PointStamped, names.frame_prefix(node, v["frame_prefix"]) + "delta_base")
        self.clock_msg = Clock()
        self._SetParametersResult = SetParametersResult
        from ...control.rt_loop import OpQueue
        self.ops = OpQueue()
        self._stop = self.stopped = threading.Event()
        self.loop = None
        self._thread = None
        # counters (loop thread)
        self.published = self.commands = self.periods = 0
        self.catchup_periods = 0          # periods run late to keep sim time = wall time
        self.dropped_periods = 0          # periods dropped from sim time (stall > max_catchup)
        self.waited_periods = 0           # pace_to_commands: periods the sim waited for a command
        self.waited_since_cmd = 0         # periods paced since the last command (the paced watchdog)
        self.fault_wall_time = 0.0        # wall time the drives faulted (measured detection times)
        self.last_cmd_step = 0
        self.wall0 = time.monotonic()
        self._t0_ns = None
        self._period_ns = int(round(self.cfg.period * 1e9))
        self._last_reject_logged = 0.0
        self.own = Ownership()
        self.services = DriveServices(self)
        self.topics = ServoTopicLoop(self)
        self.reporter = ServoReporter(self)
        # the controller in this process (bringup): the loop runs its update every period, and
        # what observers see leaves through the outbox (published off the loop thread)
        self.bus = bus
        self.composed = None
        if bus is not None:
            from .composed import ComposedCycle
            self.composed = ComposedCycle(self)
        self.log.info(f"mujoco_servo: {self.cfg.mode} at {self.cfg.rate} Hz, variant "
                      f"{self.sim.mj.variant}, {self.sim.substeps} physics substeps, drives {self.sim.drives.state}"
                      + ("; the controller in this process runs in its loop (in process)" if bus is not None else ""))

    # ------------------------------------------------------------ loop-thread operations
    def enable_for(self, gid, name):
        r = self.own.enable_for(self.sim, gid, name)
        if r[0]:
            self.waited_since_cmd = 0
        return r

    def disable(self):
        return self.own.disable(self.sim)

    def reset(self):
        return self.own.reset(self.sim)

    def periods_due(self, start_ns: int, max_catchup: int, steps: int | None = None) -> int:
        """Realtime: how many periods this cycle runs to keep sim time on the wall clock; more
        than max_catchup are dropped from sim time (counted).  steps: the sim's period count
        where it is not yet in sim.steps (steady periods, composed.py)."""
        steps = self.sim.steps if steps is None else steps
        if self._t0_ns is None:
            self._t0_ns = start_ns - steps * self._period_ns
        due = (start_ns - self._t0_ns) // self._period_ns - steps
        if due > max_catchup:
            drop = due - max_catchup
            self._t0_ns += drop * self._period_ns
            self.dropped_periods += drop
            due = max_catchup
        if due > 1:
            self.catchup_periods += due - 1
        return due

    def hold_time_one_period(self) -> None:
        """pace_to_commands: sim time waits one period for the controller (counted)."""
        self._t0_ns += self._period_ns
        self.waited_periods += 1

    def note_rejected(self) -> None:
        now = time.monotonic()
        if now - self._last_reject_logged > 1.0:
            self._last_reject_logged = now
            self.log.warn(f"rejected effort command ({self.sim.drives.rejected} so far): "
                          f"{self.sim.drives.last_reject}; holding the last valid command")

    # ------------------------------------------------------------ live parameters (executor thread)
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
                return False, str(e)
            if payload is not None:
                self.sim.set_payload(payload)
            return True, ""
        ok, why = self.run_op(apply)
        if not ok:
            return self._SetParametersResult(successful=False, reason=why)
        self.settings.take(values, P)
        self.log.info("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return self._SetParametersResult(successful=True)

    # ------------------------------------------------------------ lifecycle (executor thread)
    def start(self):
        self.services.start()
        from ...control.rt_loop import DeadlineLoop
        c = self.composed
        if c is not None:
            # the publishing thread under the loop and above a recorder (when the loop is FIFO)
            prio = self.opts.sched_fifo if self.cfg.mode == "realtime" else 0
            self.bus.start(priority=max(1, prio - 10) if prio > 0 else 0)
            self.bus.servo = c
        if self.cfg.mode == "realtime":
            tick = c.tick if c is not None else self.topics.tick
            from ..plumbing.ffi import set_timer_slack_ns
            self.loop = DeadlineLoop(self.cfg.period, tick, self.opts, name="servo-loop",
                                     set_timer_slack=set_timer_slack_ns).start()
            self._thread = self.loop.thread
        else:
            t = threading.Thread(target=c.run_lockstep if c is not None else self.topics.run,
                                 name="servo-lockstep", daemon=True)
            t.start()
            self._thread = t                  # (set once running: alive() reads it from another thread)

    def activate(self) -> tuple[bool, str]:
        self.active = True
        return True, f"the drives may be enabled (by {self.cfg.command_owner}); drives {self.sim.drives.state}"

    def deactivate(self) -> str:
        self.active = False
        r = self.run_op(self.disable)
        return f"drives disabled, brakes on ({r[1]})"

    def prepare_exit(self) -> None:
        """Every exit path: the drives off, brakes on - after their quick stop (bounded).  Drives
        that a controller in another process commands are left to it for OWNER_STOP_WAIT first:
        launch's Ctrl-C reaches both processes at once, and the controller's controlled stop (on
        the path, then the drives off) is the better stop than the drives' quick stop."""
        from ...shared.states import DriveState
        self.active = False
        if self.alive():
            if self.bus is None and self.own.owner is not None:
                t_end = time.monotonic() + OWNER_STOP_WAIT
                while self.sim.drives.state == DriveState.ENABLED and time.monotonic() < t_end and self.alive():
                    time.sleep(0.005)
            self.run_op(self.disable, timeout=0.5)
            t_end = time.monotonic() + 1.0
            while self.sim.drives.stopping and self.alive() and time.monotonic() < t_end:
                time.sleep(0.002)

    def side_nodes(self):
        return (self.rt_node,)

    def stop(self):
        super().stop()
        self.services.stop()
        if self.bus is not None:
            if self.bus.servo is self.composed:
                self.bus.servo = None
            self.composed.flush_partial()          # the loop has stopped: the last periods too
            self.bus.outbox.flush()                # before the publishers go

    def shutdown_report(self):
        self.reporter.shutdown_report()


def make_node(bus=None, overrides=None):
    """The lifecycle node (ros/plumbing/lifecycle.py) whose worker is a ServoNode (`bus`: the controller
    in this process, see ros/plumbing/bus.py; overrides: the command line's node-prefixed -p)."""
    from ..plumbing.lifecycle import ManagedNode
    make = ServoNode if bus is None else (lambda node, settings, shell: ServoNode(node, settings, shell, bus))
    return ManagedNode("mujoco_servo", declare_servo, make,
                       {"automatically_declare_parameters_from_overrides": False,
                        "parameter_overrides": (overrides or {}).get("mujoco_servo")})


def main(argv=None) -> int:
    from ..plumbing.spin import spin_node
    return spin_node("mujoco_servo", make_node, argv)


if __name__ == "__main__":
    sys.exit(main())
