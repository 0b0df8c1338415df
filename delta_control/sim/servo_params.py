"""The mujoco_servo node's parameters, the one table (see :mod:`..shared.param_table`).
config/servo.yaml ships these defaults; robot geometry and masses come from config/delta.yaml."""
from __future__ import annotations

from ..shared.param_table import Param, defaults

SERVO_PARAMS: tuple[Param, ...] = (
    Param("autostart", False, "configure and activate at start; false: wait (unconfigured) for `ros2 lifecycle "
          "set NODE configure` / `activate` (or delta-control lifecycle)", in_file=False),
    Param("mode", "realtime", "realtime: a 5 kHz deadline loop, the clock of the whole system; lockstep: one "
          "period per command (deterministic)", choices=("realtime", "lockstep")),
    Param("rate", 5000, "servo period = feedback rate", "Hz", 1, 20000, integer=True),
    Param("variant", "full", "full (distributed rod mass) | simplified (the paper's point masses)",
          choices=("full", "simplified")),
    Param("physics_timestep", 0.0001, "MuJoCo step; must divide the servo period (docs/modelling.md)", "s",
          1e-6, 1e-2),
    Param("platform_rate", 100, "delta/servo/platform_position (the true platform point); at most rate", "Hz",
          1, 20000, integer=True),
    Param("publish_clock", True, "publish clock (sim time, in this node's namespace: /clock at the root): every node "
          "of this robot runs on the servo's time"),
    Param("clock_rate", 100, "clock (each costs every use_sim_time node a Python callback); at most rate", "Hz",
          1, 20000, integer=True),
    Param("diagnostics_rate", 1.0, "/diagnostics", "Hz", 0.01, 100.0),
    Param("command_owner", "controller", "the node whose effort commands the drives take: a name relative to this "
          "node's namespace (controller -> /robot1/controller under /robot1) or a fully qualified one"),
    Param("frame_prefix", "auto", "prefix of the frame_id this node stamps (delta/servo/platform_position): "
          "auto = the namespace ('robot1/' under /robot1, '' at the root), else the text itself", in_file=False),
    Param("command_latch_us", 60.0, "realtime: wait up to this long into the period for the answer to the last "
          "feedback before stepping", "us", 0.0, 180.0),
    Param("pace_to_commands", 6, "realtime: pause the sim while the newest command is older than this many "
          "periods, so that a starved controller never leaves the arm on a held torque (0 = off: the drives hold it "
          "up to drive.command_timeout, like hardware)", "periods", 0, 1000, integer=True),
    Param("pace_timeout", 0.25, "realtime, paced: wall time the sim waits for a command before the drives fault "
          "(command timeout: the controller is gone)", "s", 0.001, 10.0),
    Param("max_catchup", 1, "realtime: most periods run in one tick after a host stall (1 = never catch up; a "
          "longer stall is dropped from sim time)", "periods", 1, 10000, integer=True),
    Param("in_process.feedback_rate", 100, "the servo in the controller's process (bringup): "
          "/delta/servo/joint_feedback for observers, published off the loop thread; at most rate", "Hz", 1, 20000,
          integer=True),
    Param("in_process.samples_rate", 1000, "the servo in the controller's process: /delta/servo/samples messages "
          "per second, each holding every period since the last (all of them recorded); must divide rate", "Hz",
          1, 20000, integer=True),
    Param("in_process.max_catchup", 10, "the servo in the controller's process, realtime: after a host stall the "
          "missed periods run back to back, each a full cycle (feedback -> controller update -> command -> step), "
          "up to this many; a longer stall is dropped from sim time", "periods", 1, 10000, integer=True),
    Param("lockstep.republish_period", 0.1, "lockstep: repeat the state while no command comes (wall time)", "s",
          0.001),
    Param("drive.torque_limit", None, "peak joint torque of each drive, at most robot.drive_torque_limit (the default)", "N m",
          0.0, from_robot="drive_torque_limit", live=True, lo_open=True),
    Param("drive.current_lag", 0.00025, "time constant of the first-order current loop", "s", 0.0),
    Param("drive.transport_delay", 0.0, "command-to-torque dead time (whole servo periods)", "s", 0.0),
    Param("drive.encoder_counts", 131072, "counts per motor revolution (x gear ratio on the joint; 0 = ideal)", "",
          0, integer=True),
    Param("drive.velocity_filter", 0.0001, "time constant of the drive's velocity estimate", "s", 0.0),
    Param("drive.viscous", 0.0, "joint-side viscous friction", "N m s/rad", 0.0, live=True),
    Param("drive.coulomb", 0.0, "joint-side Coulomb friction", "N m", 0.0, live=True),
    Param("drive.command_timeout", 0.005, "sim time the drives run on a held command without a new valid one from "
          "the owner -> FAULT, quick stop (60 N m held this long on the lightest joint inertia, 0.022 kg m^2: "
          "13.6 rad/s, 34 mrad)", "s", 0.0002, 0.25, live=True),
    Param("drive.fault_action", "brake", "brake: quick stop, then the holding brakes; coast: torque off at once",
          choices=("brake", "coast"), live=True),
    Param("drive.overspeed", 60.0, "joint speed -> FAULT, quick stop (above the trajectories' robot.max_velocity)",
          "rad/s", 1.0, 1000.0, live=True),
    Param("drive.brake_torque", 30.0, "joint-side holding torque of each motor brake (1.2 N m motor side x gear 25); "
          "it slips above it", "N m", 0.1, 1000.0, live=True),
    Param("drive.quick_stop_deceleration", None, "the drives' quick-stop ramp (torque-limited)", "rad/s^2", 1.0,
          from_robot="max_acceleration", live=True),
    Param("loop.spin_margin_us", 150.0, "spun before each deadline at normal priority (sleeps wake late)", "us",
          0.0, 190.0),
    Param("loop.fifo_spin_margin_us", 20.0, "the same when loop.thread_priority was granted (it wakes on time; "
          "150 us spun at FIFO starved the recorder)", "us", 0.0, 190.0),
    Param("loop.gc_mode", "freeze", "the loop process's garbage collector", choices=("default", "freeze", "disable")),
    Param("loop.thread_priority", 0, "realtime: SCHED_FIFO priority of the 5 kHz loop, its DDS receive threads "
          "one above (0 = normal scheduling; needs CAP_SYS_NICE or rtprio)", "", 0, 98, integer=True),
)

DEFAULTS = defaults(SERVO_PARAMS)
