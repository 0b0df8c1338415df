"""``delta-control lifecycle NODE TRANSITION``: drive a node's lifecycle, as ``ros2 lifecycle set``
does (ros2cli is not on PyPI), and say where it ended up and why.

    delta-control lifecycle /mujoco_servo configure
    delta-control lifecycle /mujoco_servo activate
    delta-control lifecycle /controller configure
    delta-control lifecycle /controller activate        # drives on, HOLD at the measured position
    delta-control lifecycle /controller get

TRANSITION: configure | activate | deactivate | cleanup | shutdown | get (print the state).
Exit 0 when the transition succeeded, 1 when the node refused it (the reason: the node's log and,
for the controller, its ~/status line, printed here), 4 when the node does not answer, 2 for bad
arguments.
"""
from __future__ import annotations

import argparse
import sys
import time

from ..ros.plumbing.lifecycle import TRANSITIONS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="delta-control lifecycle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("node", help="fully qualified node name, e.g. /controller")
    ap.add_argument("transition", choices=[*TRANSITIONS, "get"])
    ap.add_argument("--timeout", type=float, default=30.0, help="s to wait for the answer (default %(default)s)")
    args = ap.parse_args(argv)
    if not args.timeout > 0:
        ap.error(f"--timeout {args.timeout:g}: must be > 0 s")
    target = args.node if args.node.startswith("/") else f"/{args.node}"
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from ..ros.plumbing.lifecycle import lifecycle_state, request_transition
    from ..ros.plumbing.msgs import controller_state
    rclpy.init()
    node = rclpy.create_node("delta_control_lifecycle")
    try:
        if args.transition == "get":
            st = lifecycle_state(node, target, timeout=min(args.timeout, 10.0))
            print(f"{target}: {st}")
            return 4 if st.startswith("unknown") else 0
        states = []
        node.create_subscription(DiagnosticStatus, f"{target}/state", lambda m: states.append(controller_state(m)),
                                 QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        ok, st = request_transition(node, target, args.transition, args.timeout)
        if ok is None:
            print(f"{target}: {st}", file=sys.stderr)
            return 4
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
        detail = f" ({states[-1]['state']}: {states[-1]['reason']})" if states else ""
        print(f"{target}: {args.transition} {'done' if ok else 'refused'}; lifecycle state {st}{detail}",
              file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
