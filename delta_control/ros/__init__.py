"""The ROS 2 shells: the two nodes and what they share.

  servo/       the MuJoCo servo node (mujoco_servo): the sim behind simulated drives, its 5 kHz loop,
               who may command the drives, what it reports
  controller/  the controller node: its loop (one tick per feedback), the links to the servo (over
               topics, or in process), targets in, drive sequences, status and state out
  plumbing/    what both nodes use: names, QoS, parameters, the lifecycle, spin_node, the outbox,
               the wire formats, and ffi (every call past rclpy's Python API)
  bringup.py   both nodes in one process
"""
