# QoS for `ros2 bag record --qos-profile-overrides-path` (rosbag2's override format): queues deep
# enough for one second of the 5 kHz and 1 kHz topics (the default depth, 10, drops messages as
# soon as the recorder lags 2 ms), latched topics recorded latched.  Names at the root namespace:
# for a robot under /robot1 put /robot1 in front of each.  test/test_bag_times.py holds it to the
# nodes' own QoS (config/ is installed in share/delta_control/config/).
/delta/servo/joint_feedback:     # 5 kHz (two processes)
  history: keep_last
  depth: 5000
  reliability: reliable
  durability: volatile
/delta/servo/effort_command:     # 5 kHz (two processes)
  history: keep_last
  depth: 5000
  reliability: reliable
  durability: volatile
/delta/servo/samples:            # 1 kHz messages of 5 periods (one process)
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/joint_states:                   # 1 kHz (+ 50 Hz with every joint)
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/controller/reference:
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/controller/platform:
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/controller/platform_desired:
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/controller/tracking_error:
  history: keep_last
  depth: 1000
  reliability: reliable
  durability: volatile
/delta/servo/drive_state:        # latched: its newest states on joining
  history: keep_last
  depth: 50
  reliability: reliable
  durability: transient_local
/controller/status:
  history: keep_last
  depth: 50
  reliability: reliable
  durability: transient_local
/controller/state:
  history: keep_last
  depth: 50
  reliability: reliable
  durability: transient_local
