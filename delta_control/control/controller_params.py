"""The controller node's parameters, the one table (see :mod:`param_table`).  config/controller.yaml
ships these defaults; robot geometry, masses and robot-wide limits come from config/delta.yaml."""
from __future__ import annotations

from ..shared.param_table import Param, defaults

MODES = ("pid", "pid_ff", "computed_torque")
PID_KEYS = ("p", "i", "d", "i_clamp", "u_clamp", "d_filter")
JOINT_LIMIT_KEYS = ("max_velocity", "max_acceleration", "max_effort")

_GAIN_DEFAULTS = {"p": 3000.0, "i": 60000.0, "d": 20.0, "i_clamp": 20.0, "u_clamp": 60.0, "d_filter": 0.0}
_STABLE = "; p, i, d together must keep the 5 kHz loop stable on this arm (control/stability.py)"
_GAIN_TEXT = {"p": ("N m/rad", "proportional gain" + _STABLE), "i": ("N m/(rad s)", "integral gain" + _STABLE),
              "d": ("N m s/rad", "derivative gain on v_ref - v_meas" + _STABLE),
              "i_clamp": ("N m", "limit of the integral term (anti-windup), at most robot.drive_torque_limit"),
              "u_clamp": ("N m", "limit of the PID output, at most robot.drive_torque_limit"),
              "d_filter": ("s", "time constant of the derivative's low-pass (0 = none)")}
_LIMIT_ROBOT = {"max_velocity": ("max_velocity", "rad/s"), "max_acceleration": ("max_acceleration", "rad/s^2"),
                "max_effort": ("drive_torque_limit", "N m")}

CONTROLLER_PARAMS: tuple[Param, ...] = (
    Param("autostart", False, "configure and activate at start; false: wait (unconfigured) for `ros2 lifecycle "
          "set NODE configure` / `activate` (or delta-control lifecycle)", in_file=False),
    Param("mode", "pid_ff", "pid | pid_ff (the paper: PID + 1 kHz dynamics feedforward) | computed_torque; "
          "changes at run time except while TRACKING",
          choices=MODES, live=True),
    Param("loop_mode", "realtime", "realtime: answer the servo's 5 kHz feedback; lockstep: the servo steps per "
          "command (deterministic)", choices=("realtime", "lockstep")),
    Param("servo_link", "auto", "how the controller reaches its drives: topics (joint feedback, effort commands "
          "and drive services over DDS: the servo in another process) | in_process (the servo in this process, "
          "`ros2 run delta_control bringup`: its 5 kHz loop runs this controller's update every period, "
          "read -> update -> write -> step) | auto (in_process where the servo is in this process, else topics)",
          choices=("auto", "topics", "in_process")),
    Param("update_rate", 5000, "PID rate", "Hz", 1, 20000, integer=True),
    Param("dynamics_rate", 1000, "feedforward / M(q), h(q, q_dot) rate; must divide update_rate", "Hz", 1, 20000,
          integer=True),
    Param("state_publish_rate", 100, "joint_states (the actuated joints), ~/reference, ~/platform, ~/tracking_error; must divide "
          "update_rate (with the servo in this process every period is in /delta/servo/samples)", "Hz", 1, 20000, integer=True),
    Param("diagnostics_rate", 1.0, "/diagnostics", "Hz", 0.01, 100.0),
    Param("action_monitor_rate", 20.0, "~/follow_joint_trajectory feedback and its goal's checks (JTC's name)", "Hz",
          1.0, 200.0),
    Param("action.allowed_execution_duration_scaling", 1.1, "the action client's execution window (MoveIt's "
          "trajectory_execution parameter of this name, and its default): a FollowJointTrajectory goal's result comes "
          "within this x its duration + action.allowed_goal_duration_margin of its receipt, its goal-time window cut "
          "to fit (0 = no window)", "", 0.0, 10.0, live=True),
    Param("action.allowed_goal_duration_margin", 0.5, "the execution window's margin (MoveIt's, and its default)",
          "s", 0.0, 60.0, live=True),
    Param("controller_state_rate", 50.0, "~/controller_state (control_msgs/JointTrajectoryControllerState), /tf "
          "(every moving joint of the URDF) and joint_states with every joint (actuated and passive); 0 = off",
          "Hz", 0.0, 1000.0),
    Param("publish_tf", True, "publish /tf (the robot's moving joints) and /tf_static; false when "
          "robot_state_publisher draws the robot from joint_states and robot_description"),
    Param("marker_rate", 10.0, "~/markers (visualization_msgs/MarkerArray, the robot for RViz); 0 = off", "Hz",
          0.0, 100.0),
    Param("feedback_timeout", 0.250, "without new joint feedback while commanding -> FAULT (10 min soak: no "
          "spurious fault)", "s", 0.0, lo_open=True),
    Param("lockstep_feedback_timeout", 2.0, "wall time without feedback in lockstep -> FAULT", "s", 0.0),
    Param("start_tolerance", 0.002, "trajectory start vs the current reference position", "m", 0.0, live=True, lo_open=True),
    Param("velocity_tolerance", 0.05, "trajectory start vs the current reference velocity (preemption)", "m/s", 0.0, live=True, lo_open=True),
    Param("auto_approach", True, "from HOLD, prepend a jerk-limited move to a far trajectory start", live=True),
    Param("torque_margin", 0.95, "predicted |tau_ff| must stay below this fraction of max_effort", "", 0.0, 1.0, live=True),
    Param("max_cartesian_velocity", 10.0, "fastest platform speed a trajectory may ask for", "m/s", 0.0, live=True, lo_open=True),
    Param("max_cartesian_acceleration", 150.0, "largest platform acceleration a trajectory may ask for", "m/s^2", 0.0, live=True, lo_open=True),
    Param("max_duration", 60.0, "longest trajectory accepted (memory: 5 kHz samples)", "s", 0.0, live=True, lo_open=True),
    Param("max_points", 2000, "most points per trajectory message; larger ones are rejected unread", "", 1, 1000000,
          integer=True, live=True),
    Param("allow_nonzero_velocity_at_trajectory_end", False, "false: a trajectory whose last point is not at rest "
          "(constraints.stopped_velocity_tolerance) is rejected; true: it is accepted and a jerk-limited stop "
          "(half the acceleration limits) is appended, validated with it", live=True),
    Param("constraints.stopped_velocity_tolerance", 0.01, "at rest: a trajectory's last point (m/s Cartesian, "
          "rad/s joint) and the goal check (each joint's speed over the last 1 ms, rad/s)", "rad/s | m/s", 0.0,
          live=True, lo_open=True),
    Param("constraints.goal_time", 0.5, "after a trajectory's end: time to meet its goal tolerances and come to "
          "rest, else 'goal not reached' (0 = wait indefinitely)", "s", 0.0, live=True),
    Param("constraints.{joint}.trajectory", 0.02, "largest |q_ref - q| while tracking; beyond it the trajectory is "
          "aborted: the reference stops on its path, then HOLD (0 = not checked)", "rad", 0.0, live=True),
    Param("constraints.{joint}.goal", 0.005, "largest |q_ref - q| at the end for the goal to count as reached "
          "(0 = not checked)", "rad", 0.0, live=True),
    Param("constraints.cartesian.trajectory", 0.005, "Cartesian trajectories: largest platform distance from the "
          "path (checked at dynamics_rate); beyond it: abort, stop on the path, HOLD (0 = not checked)", "m", 0.0,
          live=True),
    Param("constraints.cartesian.goal", 0.001, "Cartesian trajectories: largest platform distance from the last "
          "point for the goal to count as reached (0 = not checked)", "m", 0.0, live=True),
    Param("supervision.{joint}.following_error", 0.05, "every commanding state: largest |q_ref - q| (the drives' "
          "following error window); beyond it FAULT after a controlled stop (0 = not checked)", "rad", 0.0, 1.0,
          live=True),
    Param("supervision.cartesian.following_error", 0.01, "every commanding state: largest platform distance from "
          "its desired point (dynamics_rate); beyond it FAULT after a controlled stop (0 = not checked)", "m", 0.0,
          0.2, live=True),
    Param("supervision.max_joint_speed", 55.0, "every commanding state: largest measured joint speed; beyond it "
          "FAULT after a controlled stop (the drives' own overspeed is drive.overspeed, 60)", "rad/s", 0.0, 1000.0,
          live=True),
    Param("supervision.max_command_age", 0.025, "every commanding state: the newest command answered feedback at "
          "most this old (a starved loop: the drives ran on held or stale torques); beyond it FAULT after a controlled "
          "stop (0 = not checked; a hardware-like servo's drives time out after their own drive.command_timeout, "
          "5 ms)", "s", 0.0, 1.0, live=True),
    Param("max_start_delay", 10.0, "a header.stamp further from the controller's (sim) clock is rejected", "s", 0.0, live=True),
    Param("drive_enable_timeout", 3.0, "for the drives to report enabled for this controller after enable", "s", 0.0, live=True, lo_open=True),
    Param("ff_interpolation", True, "interpolate the 1 kHz feedforward over the 5 kHz ticks"),
    Param("start_lead", 0.05, "from receipt to the start of a preempting trajectory (header.stamp 0)", "s", 0.0, 1.0, live=True),
    Param("base_frame", "delta_base", "the paper's base frame (z down): frame_id of the Cartesian topics, a link "
          "of the URDF (robot_description), the parent of the robot's frames on /tf"),
    Param("frame_prefix", "auto", "prefix of every frame this node sends (TF, frame_id): auto = the namespace "
          "('robot1/' under /robot1, '' at the root), else the text itself (robot_state_publisher's frame_prefix)",
          in_file=False),
    Param("platform_joint", "platform", "the one joint name of ~/cartesian_trajectory"),
    Param("model_mismatch_warn", 1.0, "PID integral in HOLD that flags a payload/model mismatch (1 N m ~ 1.7 kg "
          "at home; 0 = off)", "N m", 0.0, live=True),
    Param("goal.max_velocity", 0.5, "~/goal and approach moves (ruckig, jerk-limited)", "m/s", 0.0, live=True, lo_open=True),
    Param("goal.max_acceleration", 5.0, "~/goal and approach moves", "m/s^2", 0.0, live=True, lo_open=True),
    Param("goal.max_jerk", 200.0, "~/goal and approach moves", "m/s^3", 0.0, live=True, lo_open=True),
    *(Param(f"gains.{{joint}}.{k}", v, _GAIN_TEXT[k][1], _GAIN_TEXT[k][0], 0.0, live=True, lo_open=k in ("p", "d"))
      for k, v in _GAIN_DEFAULTS.items()),
    *(p for k in JOINT_LIMIT_KEYS for p in (
        Param(f"joint_limits.{{joint}}.has_{k[4:]}_limits", True, f"false: the robot's {k} applies", live=True),
        Param(f"joint_limits.{{joint}}.{k}", None, "may only tighten the robot's limit (robot.* in "
              "config/delta.yaml), which is the default", _LIMIT_ROBOT[k][1], 0.0, from_robot=_LIMIT_ROBOT[k][0],
              live=True, lo_open=True))),
    Param("loop.gc_mode", "freeze", "the loop process's garbage collector", choices=("default", "freeze", "disable")),
    Param("loop.switch_interval_us", 500.0, "GIL hand-over: validation in the I/O thread yields to the loop "
          "within this (0 = CPython's 5 ms)", "us", 0.0),
    Param("loop.thread_priority", 0, "realtime: SCHED_FIFO priority of the loop thread, its DDS receive threads one "
          "above (0 = normal scheduling; needs CAP_SYS_NICE or rtprio; must be below the servo's)", "", 0, 98,
          integer=True),
)

DEFAULTS = defaults(CONTROLLER_PARAMS)


def gain_defaults() -> dict[str, float]:
    """One joint's PID gains from the table (every joint has the same defaults)."""
    return {k: DEFAULTS[f"gains.{{joint}}.{k}"] for k in PID_KEYS}
