# MuJoCo servo hardware parameters.  Robot geometry/masses come from config/delta.yaml.
# The section /**/mujoco_servo applies in any namespace; autostart and frame_prefix are not in this file
# (see controller.yaml).
/**/mujoco_servo:
  ros__parameters:
    mode: realtime               # realtime | lockstep
    rate: 5000                   # Hz, servo period = feedback rate
    variant: full                # full (distributed rod mass) | simplified (the paper's point masses)
    physics_timestep: 0.0001     # s, MuJoCo step (2 per servo period; see docs/modelling.md)
    platform_rate: 100           # Hz, /delta/servo/platform_position
    clock_rate: 100              # Hz, /clock (sim time): every node runs on it (use_sim_time)
    diagnostics_rate: 1.0
    publish_clock: true          # /clock (sim time): every node runs on it
    pace_to_commands: 6          # realtime: pause the sim while the newest command is older than this many periods (0 = off: the drives hold it up to drive.command_timeout, like hardware)
    pace_timeout: 0.25           # s (wall), paced: no command for this long -> drive FAULT (the controller is gone)
    max_catchup: 1               # realtime: most periods run in one tick after a host stall (1 = never catch up)
    command_owner: controller    # the drives take effort commands from this node's publisher only (relative: this namespace)
    command_latch_us: 60.0       # realtime: wait up to this long into the period for the answer to the last feedback (bench: fresh 13 -> 22 %, same RTF)
    drive:
      torque_limit: 60.0         # N m joint side
      current_lag: 0.00025       # s, first-order current loop
      transport_delay: 0.0       # s
      encoder_counts: 131072     # per motor revolution (x gear ratio 25 on the joint)
      velocity_filter: 0.0001    # s
      viscous: 0.0               # N m s/rad
      coulomb: 0.0               # N m
      command_timeout: 0.005     # s (sim) on a held command -> FAULT, quick stop (60 N m for 5 ms: <= 13.6 rad/s, 34 mrad)
      fault_action: brake        # brake (quick stop, then the brakes) | coast (torque off at once)
      overspeed: 60.0            # rad/s -> FAULT, quick stop
      brake_torque: 30.0         # N m joint side per brake; slips above it
      quick_stop_deceleration: 2000.0   # rad/s^2, the drives' quick-stop ramp (robot.max_acceleration)
    in_process:                  # the servo in the controller's process (ros2 run delta_control bringup)
      feedback_rate: 100         # Hz, /delta/servo/joint_feedback for observers (every period is in samples; /joint_states 1 kHz)
      samples_rate: 1000         # Hz, /delta/servo/samples: every period, in batches of rate / samples_rate
      max_catchup: 10            # realtime: periods run back to back after a stall, each a full closed-loop cycle
    lockstep:
      republish_period: 0.1      # s (wall): repeat the state while waiting for the first command
    loop:
      spin_margin_us: 150.0      # at normal priority sleeps wake late: spin the last 150 us before each deadline
      fifo_spin_margin_us: 20.0  # the same under SCHED_FIFO (thread_priority granted): it wakes on time; 150 here starved the recorder (demo: 14-35 % recorded)
      gc_mode: freeze
      thread_priority: 0         # realtime: 0 = normal scheduling; 50 = SCHED_FIFO for the 5 kHz loop (DDS receive threads 51); make demo runs with 50
