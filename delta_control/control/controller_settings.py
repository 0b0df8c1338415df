"""From the controller's validated parameter values (name -> value, control/controller_params.py)
to its typed configuration: the core's ControllerConfig, the node's NodeSettings and the loop's
LoopOptions.  The one code path for start-up and for live changes; the checks that span more than
one parameter (rates that must divide, limits that may only tighten the robot's, gains the
sampled loop can hold, a payload the drives can carry) live here and nowhere else."""
from __future__ import annotations

from dataclasses import dataclass

from ..model.params import ParameterError


@dataclass(frozen=True)
class NodeSettings:
    """The node's own settings (the core's are ControllerConfig); from the parameter table."""
    loop_mode: str
    servo_link: str                        # topics | in_process
    state_decimation: int                  # update_rate / state_publish_rate
    lockstep_feedback_timeout: float       # s
    diagnostics_period: float              # s
    marker_rate: float                     # Hz, 0 = off
    action_monitor_rate: float             # Hz
    execution_window: tuple                # (scaling, margin s): the action client's (MoveIt's); scaling 0: none
    controller_state_rate: float           # Hz, 0 = off
    publish_tf: bool
    base_frame: str
    frame_prefix: str                      # 'auto': the namespace's (ros/plumbing/names.py)
    platform_joint: str
    mismatch_warn: float                   # N m
    start_lead: float                      # s
    max_start_delay: float                 # s
    max_points: int


def settings_from(P, v: dict):
    """(ControllerConfig, NodeSettings, LoopOptions) from validated parameter values (name ->
    value): the one code path for start-up and for live changes.  Raises ParameterError."""
    from .controller_params import JOINT_LIMIT_KEYS, PID_KEYS
    from .controller_config import ControllerConfig
    from .pid import PidGains
    from .rt_loop import LoopOptions
    from .stability import inertias_of, unstable_gain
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
    if state_rate > update_rate or update_rate % state_rate:
        raise ParameterError(f"state_publish_rate: {state_rate} Hz must divide update_rate {update_rate} Hz")
    joints = P.joint_names
    from ..model.robot import DeltaRobot
    g_home = max(abs(x) for x in DeltaRobot(P).fast.inverse_dynamics(P.home, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))[3])
    if g_home > v["torque_margin"] * min(lim["max_effort"]):
        raise ParameterError(f"robot.payload: {P.payload} kg needs {g_home:.1f} N m to hold at home, more than "
                             f"torque_margin x max_effort {v['torque_margin'] * min(lim['max_effort']):.1f} N m")
    from .supervision import SupervisionLimits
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
        marker_rate=v["marker_rate"], action_monitor_rate=v["action_monitor_rate"],
        execution_window=(v["action.allowed_execution_duration_scaling"], v["action.allowed_goal_duration_margin"]),
        controller_state_rate=v["controller_state_rate"], publish_tf=v["publish_tf"], base_frame=v["base_frame"], platform_joint=v["platform_joint"],
        frame_prefix=v["frame_prefix"],
        mismatch_warn=v["model_mismatch_warn"],
        start_lead=v["start_lead"], max_start_delay=v["max_start_delay"], max_points=v["max_points"])
    opts = LoopOptions(spin_margin_us=0.0,           # no clock of its own: the servo's feedback drives it
                       gc_mode=v["loop.gc_mode"], switch_interval_us=v["loop.switch_interval_us"],
                       sched_fifo=v["loop.thread_priority"])
    return cfg, shell, opts
