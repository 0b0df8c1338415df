# Controller parameters (ros2_control-style names).  Robot geometry, masses and the robot-wide
# limits come from config/delta.yaml (pass both files).  SI units, radians.
# The section /**/controller applies to a node named controller in any namespace (/robot1/controller).
# autostart and frame_prefix are not in this file: a node's own section would win over what a launch file
# gives every node (-p controller:autostart:=true, or the launch argument autostart:=true, sets it).
/**/controller:
  ros__parameters:
    mode: pid_ff                 # pid | pid_ff (the paper) | computed_torque
    loop_mode: realtime          # realtime (answers the servo's 5 kHz feedback) | lockstep (the servo steps per command)
    servo_link: auto             # auto | topics (the servo in another process, DDS) | in_process (bringup: the servo in this process)
    use_sim_time: false          # every stamp the controller sends is the sim time of the newest feedback anyway (no /clock subscription needed)
    update_rate: 5000            # Hz, PID
    dynamics_rate: 1000          # Hz, feedforward / M(q), h(q, q_dot); must divide update_rate
    state_publish_rate: 100      # Hz, /joint_states, ~/reference, ~/platform, ~/tracking_error (every period: /delta/servo/samples)
    diagnostics_rate: 1.0        # Hz, /diagnostics
    action_monitor_rate: 20.0    # Hz, ~/follow_joint_trajectory feedback
    action:                      # the action client's execution window (MoveIt's defaults): the result within
      allowed_execution_duration_scaling: 1.1    # this x the goal's duration
      allowed_goal_duration_margin: 0.5          # + this (s) of its receipt
    controller_state_rate: 50.0  # Hz, ~/controller_state, /tf and joint_states with the passive joints; 0 = off
    marker_rate: 10.0            # Hz, ~/markers (the robot for RViz); 0 = off
    feedback_timeout: 0.250      # s without new joint feedback while commanding -> FAULT (10 min soak: no spurious fault)
    lockstep_feedback_timeout: 2.0   # s (wall) without feedback in lockstep -> FAULT
    start_tolerance: 0.002       # m, trajectory start vs current reference
    velocity_tolerance: 0.05     # m/s, the same for velocity (preemption)
    auto_approach: true          # from HOLD, prepend a jerk-limited move to a far trajectory start
    torque_margin: 0.95          # predicted |tau_ff| must stay below this fraction of max_effort
    max_cartesian_velocity: 10.0     # m/s
    max_cartesian_acceleration: 150.0  # m/s^2
    max_duration: 60.0           # s
    max_points: 2000             # most points per trajectory message; larger ones are rejected unread
    allow_nonzero_velocity_at_trajectory_end: false   # true: a stop is appended to a trajectory that ends in motion
    max_start_delay: 10.0        # s: a header.stamp further from the controller's (sim) clock is rejected
    drive_enable_timeout: 3.0    # s for the drives to report enabled for this controller after enable
    ff_interpolation: true       # interpolate the 1 kHz feedforward over the 5 kHz ticks
    start_lead: 0.05             # s from receipt to the start of a preempting trajectory (header.stamp 0)
    model_mismatch_warn: 1.0     # N m of PID integral in HOLD that flags a payload/model mismatch (0 = off)
    base_frame: delta_base       # frames on /tf and frame_id carry frame_prefix (auto: the namespace, robot1/delta_base)
    publish_tf: true             # false when robot_state_publisher draws the robot from joint_states + robot_description
    platform_joint: platform     # the one joint name of ~/cartesian_trajectory
    goal:                        # ~/goal moves and approach moves (ruckig, jerk-limited)
      max_velocity: 0.5
      max_acceleration: 5.0
      max_jerk: 200.0
    constraints:                 # joint_trajectory_controller's names; 0 = not checked
      stopped_velocity_tolerance: 0.01   # rad/s (m/s for a Cartesian last point): at rest
      goal_time: 0.5             # s after the end to meet the goal tolerances, else "goal not reached"
      joint_1: {trajectory: 0.02, goal: 0.005}   # rad; trajectory: beyond it abort, stop on the path, HOLD
      joint_2: {trajectory: 0.02, goal: 0.005}
      joint_3: {trajectory: 0.02, goal: 0.005}
      cartesian: {trajectory: 0.005, goal: 0.001}   # m, platform vs path (Cartesian trajectories)
    supervision:                 # every commanding state; beyond a limit: controlled stop, then FAULT (0 = off)
      joint_1: {following_error: 0.05}   # rad, |q_ref - q| (the drives' following error window)
      joint_2: {following_error: 0.05}
      joint_3: {following_error: 0.05}
      cartesian: {following_error: 0.01}   # m, platform vs its desired point
      max_joint_speed: 55.0      # rad/s (the drives' own overspeed: 60)
      max_command_age: 0.025     # s, the newest command's feedback age (the drives' own timeout: 5 ms)
    gains:                       # per joint: u = p e + i int(e) + d (v_ref - v_meas)
      joint_1: {p: 3000.0, i: 60000.0, d: 20.0, i_clamp: 20.0, u_clamp: 60.0, d_filter: 0.0}
      joint_2: {p: 3000.0, i: 60000.0, d: 20.0, i_clamp: 20.0, u_clamp: 60.0, d_filter: 0.0}
      joint_3: {p: 3000.0, i: 60000.0, d: 20.0, i_clamp: 20.0, u_clamp: 60.0, d_filter: 0.0}
    joint_limits:                # may only tighten robot.* limits; omitted keys default to them
      joint_1: {has_velocity_limits: true, max_velocity: 50.0, has_acceleration_limits: true, max_acceleration: 2000.0, has_effort_limits: true, max_effort: 60.0}
      joint_2: {has_velocity_limits: true, max_velocity: 50.0, has_acceleration_limits: true, max_acceleration: 2000.0, has_effort_limits: true, max_effort: 60.0}
      joint_3: {has_velocity_limits: true, max_velocity: 50.0, has_acceleration_limits: true, max_acceleration: 2000.0, has_effort_limits: true, max_effort: 60.0}
    loop:
      gc_mode: freeze
      switch_interval_us: 500.0  # GIL hand-over: validation in the I/O thread yields to the loop within 0.5 ms
      thread_priority: 0         # realtime: 0 = normal scheduling; 40 = SCHED_FIFO for the loop thread (DDS receive threads 41), below the servo's 50. make demo runs with 50/40/30 (demo --thread-priorities)
