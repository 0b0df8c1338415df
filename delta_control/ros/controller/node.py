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
Lifecycle   a managed node (ros/plumbing/lifecycle.py; `ros2 lifecycle set /controller ...` or
            `delta-control lifecycle /controller ...`):
              configure   topics, services, loop up; IDLE, not commanding
              activate    STARTING (re-seeded from the measured state, hold torque commanded) ->
                          drives enabled for this controller -> HOLD once they confirm; from a
                          FAULT it first clears the drives' and the controller's faults
              deactivate  IDLE, drives off (brakes); a FAULT deactivates by itself and stays latched
              cleanup / shutdown   drives off, everything torn down
The parts, one job each: ControllerLoop (controller_loop.py: the update, the same for both
servo links), TopicLink (topic_link.py) or InProcessLink (in_process.py): how feedback and
commands travel; TargetIntake (target_intake.py): trajectories in; DriveSequences
(drive_sequences.py): enable, reset, controlled stop; StatusReporter (controller_status.py):
~/status, ~/state, /diagnostics; MarkerPublisher (markers.py).
"""
from __future__ import annotations

import sys

from ...model.params import ParameterError
from ...shared.states import TRACKING


def declare_controller(node):
    """Declare every parameter from the table (control/controller_params.py) and the robot's,
    and validate the whole (settings_from): a DeclaredParams, or ParameterError naming the key."""
    from ...control.controller_params import CONTROLLER_PARAMS
    from ...control.controller_settings import settings_from
    from ..plumbing import params
    P = params.declare_robot(node)
    v = params.declare_table(node, CONTROLLER_PARAMS, P)
    settings_from(P, v)
    return params.DeclaredParams(P, v, CONTROLLER_PARAMS)


MISSING_OFF = {"control_msgs": "~/follow_joint_trajectory and ~/controller_state", "tf2_msgs": "/tf and /tf_static"}


def optional_interface(module: str) -> bool:
    """Does an interface package that a minimal ROS install may lack import here?"""
    import importlib
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        return False


class ControllerNode:
    """The controller's worker, from the lifecycle's configure to its cleanup (ros/plumbing/lifecycle.py):
    it builds the parts and answers the lifecycle and parameter requests."""

    def __init__(self, node, settings, lifecycle, bus=None):
        import rclpy

        from ...control.controller_settings import settings_from
        from ...model.robot import DeltaRobot
        from .loop import ControllerLoop
        from .status import StatusReporter
        from .drive_sequences import DriveSequences
        from .markers import MarkerPublisher
        from .target_intake import TargetIntake
        self.node, self.settings = node, settings
        self.log = node.get_logger()
        cfg, shell, opts = settings_from(settings.P, settings.values)
        # servo_link in_process: the servo's loop in this process runs the update every period
        self.bus = bus if shell.servo_link in ("in_process", "auto") else None
        if shell.servo_link == "in_process" and bus is None:
            raise ParameterError("servo_link: in_process needs the servo in this process (ros2 run delta_control "
                                 "bringup); a controller of its own reaches its servo over topics")
        in_process = self.bus is not None
        # what the loop publishes leaves through an outbox thread (plumbing/outbox.py): the bus's
        # in process, one of its own with the servo elsewhere
        from ..plumbing.outbox import Outbox
        self.outbox = self.bus.outbox if in_process else Outbox("controller-outbox", period=0.002)
        out = self.outbox.put
        from .state_topics import StateTopics
        from .status import StatusOut
        self.loop = loop = ControllerLoop(DeltaRobot(settings.P), (cfg, shell, opts), StatusOut(node, out))
        loop.topics = StateTopics(node, loop, out)
        self.status = StatusReporter(node, loop, lifecycle)
        from ..plumbing.rclpy_tools import side_node
        self.rt_node = side_node(node, "_controller_rt")
        base = node.get_fully_qualified_name()
        if in_process:
            from .in_process import InProcessDrives, InProcessLink
            loop.link = InProcessLink(loop, self.bus)
            loop.drives = InProcessDrives(self.bus, loop.call, base)
        else:
            from .drive_client import TopicDrives
            from .topic_link import TopicLink
            loop.link = TopicLink(node, self.rt_node, loop)
            loop.drives = TopicDrives(rclpy, side_node(node, "_controller_clients"))
        self.sequences = DriveSequences(loop, loop.drives, self.log, lifecycle.stopping)
        frame = loop.topics.base_frame_id
        self.intake = TargetIntake(node, loop, self.status, frame)
        self.markers = MarkerPublisher(node, loop, shell.marker_rate, frame)
        # the interfaces of ros2_control's tools: control_msgs and tf2_msgs, where they import
        self.action = None
        have = {pkg: optional_interface(mod) for pkg, mod in (("control_msgs", "control_msgs.action"),
                                                              ("tf2_msgs", "tf2_msgs.msg"))}
        missing = [f"{MISSING_OFF[p]} ({p} does not import: install ros-jazzy-{p.replace('_', '-')}; a pip-only "
                   "venv: make venv builds it)" for p, ok in have.items() if not ok]
        if missing:
            self.log.warn("running without " + "; without ".join(missing))
        if have["control_msgs"]:
            from .controller_state import ControllerState
            from .follow_joint_trajectory import FollowJointTrajectoryServer
            self.action = FollowJointTrajectoryServer(node, loop, self.intake, lifecycle, shell.action_monitor_rate)
            if optional_interface("control_msgs.srv"):
                from .query_state import QueryState
                self.query_state = QueryState(node, loop, lifecycle)
            loop.topics.slow.append(ControllerState(node, loop).encode)
        from .robot_model import RobotModel
        self.robot_model = RobotModel(node, loop, loop.topics.frame_prefix, tf=have["tf2_msgs"] and shell.publish_tf)
        loop.topics.slow.append(self.robot_model.encode)
        from rcl_interfaces.msg import SetParametersResult
        self._SetParametersResult = SetParametersResult
        from ...control.pid import status as pid_status
        from ...model.compiled import status as model_status
        (self.log.info if loop.core.fast.compiled else self.log.warn)(f"model: {model_status()}")
        (self.log.info if loop.core.command.pid.compiled else self.log.warn)(f"PID: {pid_status()}")
        self.log.info(f"controller: mode {cfg.mode}, {shell.loop_mode} loop, PID {cfg.update_rate} Hz, "
                      f"dynamics {cfg.dynamics_rate} Hz, servo link {loop.link.name}; state {loop.core.state}")

    # ------------------------------------------------------------ lifecycle (executor thread)
    def start(self):
        loop = self.loop
        if self.bus is not None:
            from dataclasses import replace

            from ...control.rt_loop import apply_interpreter_options
            # the process's GIL hand-over and collector (the servo's loop thread runs this
            # controller's update; its own thread options are the servo's)
            apply_interpreter_options(replace(loop.opts, gc_mode="default"))
        else:
            self.outbox.start()
            loop.drives.start()
        loop.link.start()

    def _set_active(self, on: bool) -> None:
        loop = self.loop
        loop.post(lambda: setattr(loop, "active", on))

    def activate(self) -> tuple[bool, str]:
        self._set_active(True)
        ok, msg = self.sequences.activate()
        if not ok:
            self._set_active(False)
        return ok, msg

    def deactivate(self) -> str:
        if self.action is not None:
            self.action.deactivating()
        msg = self.sequences.deactivate()
        self._set_active(False)
        return msg

    def prepare_exit(self) -> None:
        self.sequences.prepare_exit(self.alive())

    def alive(self) -> bool:
        return self.loop.link.alive()

    def loop_error(self):
        return None

    def stop(self):
        if self.action is not None:
            self.action.destroy()           # (not one of the entities the lifecycle shell removes)
            self.action = None
        self.loop.link.stop()
        if self.bus is None:
            self.loop.drives.stop()
            self.outbox.stop()

    def side_nodes(self):
        return (self.rt_node,) if self.bus is not None else (self.rt_node, self.loop.drives.node)

    def shutdown_report(self):
        self.outbox.flush()
        self.status.publish_status()
        s = self.loop.statistics()
        self.log.info(f"stopped in {self.loop.core.state}: {self.loop.commands} commands published; "
                      + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items()))

    # ------------------------------------------------------------ live parameters (executor thread)
    def on_params(self, params):
        """Live parameters (the table's `live` ones; rclpy refuses the read-only ones before this
        is called): the new values go through the same checks and config code as at start-up
        (settings_from), here, and are posted to the loop, which applies them between two ticks
        (ControllerCore.reconfigure: gains bumpless, limits and constraints for the next target
        and the next check).  `mode` and robot.payload are refused while the snapshot shows
        TRACKING; one that arrives as a trajectory starts waits for its end (said on ~/status)."""
        from ...control.controller_settings import settings_from
        from ...model.robot import DeltaRobot
        loop, snap = self.loop, self.loop.snap
        try:
            values, P = self.settings.proposed(params)      # robot.payload: the model's (the servo has its own)
            cfg, shell, _ = settings_from(P, values)
        except ValueError as e:                             # ParameterError is one
            return self._SetParametersResult(successful=False, reason=str(e))
        robot = None if P is self.settings.P else DeltaRobot(P)
        what = "mode" if cfg.mode != snap.cfg.mode else "robot.payload" if robot is not None else ""
        if what and snap.state == TRACKING:
            return self._SetParametersResult(successful=False, reason=(
                f"{what}: cannot change while TRACKING ({snap.reason}); nothing changed"))
        loop.post(lambda: loop.reconfigure(cfg, shell, robot, what))
        self.settings.take(values, P)
        loop.status.note("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return self._SetParametersResult(successful=True)


def make_node(bus=None, overrides=None):
    """The lifecycle node (ros/plumbing/lifecycle.py) whose worker is a ControllerNode (`bus`: the servo
    in this process, see ros/plumbing/bus.py; servo_link in_process needs it)."""
    from ..plumbing.lifecycle import ManagedNode

    def declare(node):
        d = declare_controller(node)
        if d.values["servo_link"] == "in_process" and bus is None:
            raise ParameterError("servo_link: in_process needs the servo in this process: run `ros2 run "
                                 "delta_control bringup` (a controller of its own reaches its servo over topics)")
        return d
    make = ControllerNode if bus is None else (lambda node, settings, shell: ControllerNode(node, settings, shell, bus))
    return ManagedNode("controller", declare, make, {"parameter_overrides": (overrides or {}).get("controller")},
                       unique=True)


def main(argv=None) -> int:
    from ..plumbing.spin import spin_node
    return spin_node("controller", make_node, argv)


if __name__ == "__main__":
    sys.exit(main())
