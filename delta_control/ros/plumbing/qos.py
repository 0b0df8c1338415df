"""The package's QoS profiles, one place (documented in docs/interfaces.md).

  * hot topics (effort command, joint feedback, 5 kHz): publishers RELIABLE, KEEP_LAST 1000
    (200 ms), so a reliable reader (lockstep, a recorder) can subscribe and have a sample it missed
    in a stall sent again.  Not deeper: with 5000 (1 s) a lagging recorder's repair traffic
    starved the servo at normal priority into a stale-feedback FAULT (bench, 2 of 2 runs; none at
    1000, 200 or 10 in 2 runs each); shallower loses messages: under SCHED_FIFO the demo lost up
    to 0.3 % at 10 and 1.7 % once at 200, none in 3 of 3 runs at 1000; realtime readers take BEST_EFFORT and only
    the newest sample; lockstep readers take RELIABLE (a lost sample would stall lockstep).
  * state topics (/joint_states, ~/reference, platform, error, 1 kHz; /clock): RELIABLE,
    KEEP_LAST 1000 (1 s at 1 kHz), for the same reason.
  * ~/status and /delta/servo/drive_state: publishers RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 50, so
    a recorder that missed a brief state can have it again; readers that want only the current
    state subscribe with depth 1 (LATCHED) and late joiners get the newest.
  * /diagnostics: the ROS default (RELIABLE, KEEP_LAST 10).
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

HOT_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
HOT_SUB_REALTIME = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
HOT_SUB_LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# the drive state's second reader: what arrives now (a reliable reader that lost a sample holds the
# newer ones until the writer's next heartbeat, ~2.4 s measured after a stall of the reader's process)
LIVE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                  durability=DurabilityPolicy.VOLATILE)
LATCHED_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
