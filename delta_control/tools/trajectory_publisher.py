"""``trajectory_publisher`` (also ``delta-control trajectory``): generate, validate and publish a
target trajectory for the controller.

    trajectory_publisher line --axis x [--center 0 0 0.32] [--length 0.525] [--vmax 7] [--amax 100]
    trajectory_publisher scurve --start X Y Z --end X Y Z [--vmax 2] [--amax 50] [--jmax 2000]
    trajectory_publisher pick-place [--cycles 3] [--center 0 0 0.40] [--vmax 4] [--amax 100] [--jmax 5000]
    trajectory_publisher circle [--center 0 0 0.35] [--radius 0.1] [--vmax 1] [--revolutions 2]
    trajectory_publisher waypoints FILE.csv|FILE.yaml [--vmax 1] ...
Common: --rate 1000 (points per second sent), --dry-run (validate and print only),
        --joint-space (send trajectory_msgs/JointTrajectory instead of the Cartesian one),
        --topic, --params-file FILE (robot and controller limits), --wait (until it finishes).

Validation is the controller's own (the same code, offline): workspace and singularity margins,
speed/acceleration limits, and the feedforward torque predicted by one batch inverse-dynamics
call, against the drive limit.  A trajectory that fails is not published (exit code 3).

With --wait it waits for the trajectory's result (a --joint-space one is sent as a
FollowJointTrajectory goal to /controller/follow_joint_trajectory, as MoveIt sends it):
exit 0 SUCCESSFUL (goal tolerances met within constraints.goal_time), 3 rejected by the
controller, 4 no controller, 5 FAULT, 6 timed out, 7 PATH_TOLERANCE_VIOLATED (aborted, stopped
on the path), 8 GOAL_TOLERANCE_VIOLATED.  Bad options exit 2.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


RESULT_EXIT = {"SUCCESSFUL": 0, "PATH_TOLERANCE_VIOLATED": 7, "GOAL_TOLERANCE_VIOLATED": 8}


def make_trajectory(args):
    from ..control import trajectory as tj
    if args.kind == "line":
        return tj.LineTrajectory(*_line_ends(args), tj.Trapezoid(args.length, args.vmax, args.amax)), "paper line"
    if args.kind == "scurve":
        a, b = np.array(args.start, float), np.array(args.end, float)
        return tj.LineTrajectory(a, b, tj.SCurve(float(np.linalg.norm(b - a)), args.vmax, args.amax, args.jmax)), "S-curve line"
    if args.kind == "pick-place":
        return tj.pick_and_place(args.center, cycles=args.cycles, v_max=args.vmax, a_max=args.amax, j_max=args.jmax,
                                 dwell=args.dwell), f"pick-and-place x{args.cycles}"
    if args.kind == "circle":
        return tj.CircleTrajectory(np.array(args.center), args.radius, args.vmax, args.amax, args.jmax,
                                   args.revolutions), "circle"
    if args.kind == "waypoints":
        return tj.waypoints(tj.load_waypoints(args.file), args.vmax, args.amax, args.jmax), f"waypoints {args.file}"
    raise ValueError(args.kind)


def _line_ends(args):
    d = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}[args.axis]
    c = np.array(args.center, float)
    return c - d * args.length / 2, c + d * args.length / 2


def validate_offline(robot, cfg, t, p, v, a):
    """Validate like the controller would from HOLD at the trajectory's start.  Returns the Reference."""
    from ..control.admission import TrajectoryRejected
    from ..control.core import ControllerCore
    if not np.isfinite(p[0]).all():
        raise TrajectoryRejected(f"start point {p[0]} is not finite")
    code, reason = robot.workspace_check(p[0])
    if code:
        raise TrajectoryRejected(f"start {np.round(p[0], 4).tolist()} m is not usable ({reason})")
    core = ControllerCore(robot, cfg)
    core.hold_at(robot.inverse_kinematics(p[0]), np.zeros(3), 0.0)
    return core.admit(core.admission.cartesian, None, t, p, v, a, 0.0, "offline")


def _accel_line(t, a, ref) -> str:
    """The planned peak acceleration, and what the controller's quintic interpolation between the
    published points makes of it (it overshoots next to an acceleration step: the trapezoid's)."""
    sampled = np.linalg.norm(ref.pdd, axis=1).max()
    if a is None:
        return f"  peak accel      {sampled:.2f} m/s^2 (as the controller samples it)"
    planned = np.linalg.norm(np.asarray(a), axis=1).max()
    line = f"  peak accel      {planned:.2f} m/s^2 planned"
    if sampled > 1.01 * planned:
        rate = (len(t) - 1) / t[-1] if t[-1] > 0 else 0.0
        line += (f"; {sampled:.2f} m/s^2 between the {rate:.0f} Hz points as the controller interpolates them "
                 "(quintic Hermite at the acceleration steps; --rate 5000 publishes at the PID rate)")
    return line


def summary(t, p, v, a, ref, cfg, P) -> str:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    lim = cfg.torque_margin * min(cfg.torque_limit or P.drive_torque_limit, P.drive_torque_limit)
    lines = [f"  duration        {t[-1]:.3f} s, {len(t)} points",
             f"  path length     {seg:.4f} m",
             f"  peak speed      {np.linalg.norm(ref.pd, axis=1).max():.3f} m/s (as the controller samples it)",
             _accel_line(t, a, ref),
             f"  peak joint rate {np.abs(ref.qd).max():.2f} rad/s (limit {P.max_velocity:g})"]
    for j in range(3):
        lines.append(f"  joint {j + 1} torque  {ref.peak_tau[j]:6.2f} N m predicted peak / {lim:.1f} N m allowed "
                     f"({100 * ref.peak_tau[j] / P.drive_torque_limit:.0f} % of the drive limit)")
    return "\n".join(lines)


def _common_options(in_subcommand: bool) -> argparse.ArgumentParser:
    """The options every kind takes, before or after the subcommand (`line --axis x --wait`);
    after it they only override what was given (SUPPRESS keeps the value from before)."""
    p = argparse.ArgumentParser(add_help=False)

    def d(v):
        return argparse.SUPPRESS if in_subcommand else v
    p.add_argument("--rate", type=float, default=d(1000.0), help="points per second in the message")
    p.add_argument("--dry-run", action="store_true", default=d(False), help="validate and print; publish nothing")
    p.add_argument("--joint-space", action="store_true", default=d(False),
                   help="publish a JointTrajectory (IK done here)")
    p.add_argument("--topic", default=d(None), help="default /controller/cartesian_trajectory (or joint_trajectory)")
    p.add_argument("--params-file", default=d(None), help="robot parameter YAML (default: config/delta.yaml)")
    p.add_argument("--wait", action="store_true", default=d(False),
                   help="wait for the trajectory's result (exit code: see above)")
    p.add_argument("--timeout", type=float, default=d(60.0))
    p.add_argument("--max-points", type=int, default=d(None), help="the controller's max_points (default: its "
                   "parameter table)")
    return p


def build_parser():
    ap = argparse.ArgumentParser(prog="trajectory_publisher", description=__doc__, parents=[_common_options(False)],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="kind", required=True)

    def kind(name, **kw):
        return sub.add_parser(name, parents=[_common_options(True)], **kw)
    li = kind("line", help="the paper's trapezoidal line")
    li.add_argument("--axis", choices=["x", "y", "z"], default="x")
    li.add_argument("--center", type=float, nargs=3, default=[0.0, 0.0, 0.32])
    li.add_argument("--length", type=float, default=0.525)
    li.add_argument("--vmax", type=float, default=7.0)
    li.add_argument("--amax", type=float, default=100.0)
    sc = kind("scurve", help="jerk-limited line")
    sc.add_argument("--start", type=float, nargs=3, required=True)
    sc.add_argument("--end", type=float, nargs=3, required=True)
    pp = kind("pick-place", help="25/305/25 mm cycles")
    pp.add_argument("--cycles", type=int, default=3)
    pp.add_argument("--center", type=float, nargs=3, default=[0.0, 0.0, 0.40])
    pp.add_argument("--dwell", type=float, default=0.05)
    ci = kind("circle", help="horizontal circle")
    ci.add_argument("--center", type=float, nargs=3, default=[0.0, 0.0, 0.35])
    ci.add_argument("--radius", type=float, default=0.1)
    ci.add_argument("--revolutions", type=float, default=2.0)
    wp = kind("waypoints", help="S-curve lines through points from a CSV or YAML file")
    wp.add_argument("file")
    for p_, (v, a, j) in ((sc, (2.0, 50.0, 2000.0)), (pp, (4.0, 100.0, 5000.0)), (ci, (1.0, 20.0, 1000.0)),
                          (wp, (1.0, 20.0, 1000.0))):
        p_.add_argument("--vmax", type=float, default=v)
        p_.add_argument("--amax", type=float, default=a)
        p_.add_argument("--jmax", type=float, default=j)
    return ap


# (option, lowest, highest, lowest allowed itself): every number on the command line is checked
# before anything is generated (a --dwell of 1e9 s once tried to allocate 36 TiB)
_RANGES = {"rate": (0.0, 20000.0, False), "timeout": (0.0, 3600.0, False), "length": (0.0, 2.0, False),
           "vmax": (0.0, 20.0, False), "amax": (0.0, 1000.0, False), "jmax": (0.0, 1e6, False),
           "dwell": (0.0, 60.0, True), "cycles": (1, 1000, True), "radius": (0.0, 1.0, False),
           "revolutions": (0.0, 100.0, False), "center": (-2.0, 2.0, True), "start": (-2.0, 2.0, True),
           "end": (-2.0, 2.0, True)}


def _controller_setting(key):
    from ..control.controller_params import DEFAULTS
    return DEFAULTS[key]


def check_numbers(args) -> str | None:
    """The first out-of-range or non-finite number, said with its option, or None."""
    for name, (lo, hi, closed) in _RANGES.items():
        val = getattr(args, name, None)
        if val is None:
            continue
        for x in (val if isinstance(val, list) else [val]):
            if not np.isfinite(x) or x > hi or x < lo or (x == lo and not closed):
                bound = "[" if closed else "("
                return f"--{name.replace('_', '-')} {x:g}: must be finite and in {bound}{lo:g}, {hi:g}]"
    return None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    argv = argv[: argv.index("--ros-args")] if ros_args else argv
    ap = build_parser()
    args = ap.parse_args(argv)
    bad = check_numbers(args)
    if bad:
        ap.error(bad)                      # usage + the reason, exit code 2
    from ..control.admission import TrajectoryRejected
    from ..control.controller_config import ControllerConfig
    from ..model.robot import DeltaRobot
    from ..model.params import DeltaParams, ParameterError
    try:
        P = DeltaParams.from_yaml(args.params_file) if args.params_file else DeltaParams.default()
        traj, name = make_trajectory(args)
    except (ParameterError, ValueError, OSError) as e:
        print(f"trajectory_publisher: {e}", file=sys.stderr)
        return 2
    robot = DeltaRobot(P)
    cfg = ControllerConfig(torque_limit=P.drive_torque_limit)
    if args.max_points is None:
        args.max_points = _controller_setting("max_points")
    n_pts = int(traj.duration * args.rate) + 1
    if traj.duration > cfg.max_duration:
        print(f"[trajectory] REJECTED, not published: duration {traj.duration:.1f} s exceeds the controller's "
              f"max_duration {cfg.max_duration:g} s", file=sys.stderr)
        return 3
    if n_pts > args.max_points:
        print(f"[trajectory] REJECTED, not published: {n_pts} points at --rate {args.rate:g} exceed the controller's "
              f"max_points {args.max_points}; use --rate {args.max_points / max(traj.duration, 1e-9):.0f} or less "
              "(the controller interpolates between points)", file=sys.stderr)
        return 3
    t, p, v, a = traj.sample_uniform(args.rate)
    print(f"[trajectory] {name}: validating {len(t)} points ...", flush=True)
    try:
        ref = validate_offline(robot, cfg, t, p, v, a)
    except TrajectoryRejected as e:
        print(f"[trajectory] REJECTED, not published: {e}", file=sys.stderr)
        return 3
    print(summary(t, p, v, a, ref, cfg, P))
    if args.dry_run:
        print("[trajectory] dry run: nothing published")
        return 0
    return publish(args, t, p, v, a, ref, P, ros_args)


def _has_action() -> bool:
    try:
        import control_msgs.action  # noqa: F401
        return True
    except ImportError:
        return False


def _follow(node, msg, timeout: float) -> int:
    """Send the joint trajectory as a FollowJointTrajectory goal and wait for its result."""
    import rclpy
    from control_msgs.action import FollowJointTrajectory
    from rclpy.action import ActionClient
    R = FollowJointTrajectory.Result
    client = ActionClient(node, FollowJointTrajectory, "controller/follow_joint_trajectory")
    if not client.wait_for_server(timeout_sec=5.0):
        print("[trajectory] no controller/follow_joint_trajectory server (is the controller running?)", file=sys.stderr)
        return 4
    goal = FollowJointTrajectory.Goal(trajectory=msg)
    fut = client.send_goal_async(goal, feedback_callback=lambda _f: None)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
    if not fut.done() or not fut.result().accepted:
        print("[trajectory] goal rejected (is the controller active?)", file=sys.stderr)
        return 3
    print("[trajectory] goal accepted on /controller/follow_joint_trajectory", flush=True)
    res = fut.result().get_result_async()
    rclpy.spin_until_future_complete(node, res, timeout_sec=timeout)
    if not res.done():
        print("[trajectory] timed out waiting for the controller", file=sys.stderr)
        return 6
    r = res.result().result
    print(f"[trajectory] result: error_code {r.error_code}: {r.error_string}", flush=True)
    if r.error_string.startswith("controller FAULT"):
        return 5
    return {R.SUCCESSFUL: 0, R.PATH_TOLERANCE_VIOLATED: 7, R.GOAL_TOLERANCE_VIOLATED: 8}.get(r.error_code, 3)


def publish(args, t, p, v, a, ref, P, ros_args) -> int:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from ..ros.plumbing.msgs import cartesian_trajectory_msg, joint_trajectory_msg
    rclpy.init(args=["trajectory_publisher", *ros_args])
    node = rclpy.create_node("trajectory_publisher")
    try:
        if args.joint_space:
            from trajectory_msgs.msg import JointTrajectory
            topic = args.topic or "controller/joint_trajectory"
            k = np.minimum(np.round(t * _controller_setting("update_rate")).astype(int), ref.n - 1)  # validated samples
            msg = joint_trajectory_msg(t, ref.q[k], ref.qd[k], ref.qdd[k], P.joint_names)
            if args.wait and not args.topic and _has_action():
                return _follow(node, msg, args.timeout)     # as MoveIt sends it: FollowJointTrajectory
            pub = node.create_publisher(JointTrajectory, topic, 10)
        else:
            from trajectory_msgs.msg import MultiDOFJointTrajectory
            topic = args.topic or "controller/cartesian_trajectory"
            pub = node.create_publisher(MultiDOFJointTrajectory, topic, 10)
            msg = cartesian_trajectory_msg(t, p, v, a)
        from diagnostic_msgs.msg import DiagnosticStatus
        from ..ros.plumbing.msgs import controller_state
        status = []
        state_sub = node.create_subscription(DiagnosticStatus, "controller/state",
                                             lambda m: status.append(controller_state(m)),
                                             QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        t0 = time.monotonic()
        while pub.get_subscription_count() == 0 or args.wait and state_sub.get_publisher_count() == 0:
            if time.monotonic() - t0 > 5.0:
                print(f"[trajectory] nobody subscribes to {topic} (is the controller running?)", file=sys.stderr)
                return 4
            rclpy.spin_once(node, timeout_sec=0.05)
        # every subscriber, not only the first: a recorder matched a moment later would miss the
        # one message.  Wait (at most 5 s) until this publisher has matched every subscription the
        # ROS graph shows and the count has not changed for 2.5 s: the reader's side of a match
        # can come later than this side's under load, and a (volatile) reader that matches after
        # the message never gets it - acknowledged, not delivered (README's deploy test: the
        # recorder missed it in 4 of 10 runs at 1 s, 0 of 11 at 2.5 s).
        n_subs, t_same, t_end = pub.get_subscription_count(), time.monotonic(), time.monotonic() + 5.0
        while time.monotonic() < t_end and (time.monotonic() - t_same < 2.5
                                            or pub.get_subscription_count() < node.count_subscribers(topic)):
            rclpy.spin_once(node, timeout_sec=0.05)
            if pub.get_subscription_count() != n_subs:
                n_subs, t_same = pub.get_subscription_count(), time.monotonic()
        t_quiet = time.monotonic() + 0.3          # the latched history arrives first: it is not about this target
        while time.monotonic() < t_quiet:
            n = len(status)
            rclpy.spin_once(node, timeout_sec=0.05)
            if len(status) != n:
                t_quiet = time.monotonic() + 0.3
        n0 = len(status)
        pub.publish(msg)
        print(f"[trajectory] published {len(t)} points on {topic}", flush=True)
        if args.wait:
            t0 = time.monotonic()
            tracking = False
            while time.monotonic() - t0 < args.timeout:
                rclpy.spin_once(node, timeout_sec=0.05)
                for s in status[n0:]:
                    print(f"[trajectory] controller: {s['state']}: {s['reason']}", flush=True)
                    if s["event"] == "rejected":
                        return 3
                    if s["event"] != "transition":
                        continue
                    if s["state"] == "TRACKING":
                        tracking = True
                    if s["state"] == "FAULT":
                        return 5
                    if tracking and s["state"] == "HOLD" and s.get("result"):
                        return RESULT_EXIT[s["result"]]
                n0 = len(status)
            print("[trajectory] timed out waiting for the controller", file=sys.stderr)
            return 6
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
