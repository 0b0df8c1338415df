"""``make demo`` / ``delta-control demo``: the simulated robot under control, end to end.

Starts the bag recorder, the MuJoCo servo and the controller; enables the drives; runs the
paper's 7 m/s lines along x and y and pick-and-place cycles; stops everything cleanly (Ctrl-C
too: the bag is always closed); writes the report into --out and prints the summary table.

    delta-control demo [--mode realtime|lockstep] [--servo-link in_process|topics] [--out out] [--cycles 3] [--quick]

By default the servo and the controller run in one process (``bringup``: the servo's 5 kHz loop
runs the controller's update every period); ``--servo-link topics`` runs them as two processes
that talk over DDS.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ..control.controller_params import DEFAULTS as CONTROLLER_DEFAULTS

# realtime: the sim waits while the newest command is older than this many periods (1.2 ms):
# 6 against 3 took the demo's real-time factor from 0.68-0.70 to 0.82 (A/B, recorder on)
DEFAULT_PACE = 6
# SCHED_FIFO priorities of the servo's loop, the controller's loop and the recorder's writer in
# realtime (the nodes' own defaults are 0, normal scheduling); shared with bench.soak
DEFAULT_THREAD_PRIORITIES = (50, 40, 30)


def say(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


class Client:
    """The demo's own ROS node: enable, publish targets, follow the controller's status."""

    def __init__(self):
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import String
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from geometry_msgs.msg import PointStamped
        from diagnostic_msgs.msg import DiagnosticArray
        self.rclpy = rclpy
        self.node = rclpy.create_node("delta_demo")
        from diagnostic_msgs.msg import DiagnosticStatus
        from ..ros.plumbing.msgs import controller_state
        self.states: list[dict] = []          # the controller's ~/state, structured
        self.diag: dict = {}
        self.node.create_subscription(DiagnosticStatus, "controller/state",
                                      lambda m: self.states.append(controller_state(m)),
                                      QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.traj_pub = self.node.create_publisher(MultiDOFJointTrajectory, "controller/cartesian_trajectory", 10)
        self.goal_pub = self.node.create_publisher(PointStamped, "controller/goal", 10)
        self.mark_pub = self.node.create_publisher(String, "demo/segment", 10)
        from lifecycle_msgs.srv import ChangeState
        self.lifecycle_cli = self.node.create_client(ChangeState, "/controller/change_state")
        self._String, self._Point = String, PointStamped

    def _on_diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.05, max(0.0, t_end - time.monotonic())))

    def wait_ready(self, procs, timeout: float = 30.0) -> None:
        t0 = time.monotonic()
        while not self.lifecycle_cli.service_is_ready():
            for p in procs:
                if not p.alive():
                    raise RuntimeError(f"{p.name} exited early:\n{p.log()[-2000:]}")
            if time.monotonic() - t0 > timeout:
                raise RuntimeError("the controller did not come up in time")
            self.spin(0.1)

    def bring_up(self, settle: float, recorder, heard: tuple[str, ...]) -> str:
        """The controller through its lifecycle: configure, `settle` s for the recorder to match
        the publishers configure created and until it is receiving the `heard` topics (the ones
        whose counts the report compares), then activate (drives on, HOLD)."""
        from ..ros.plumbing.lifecycle import request_transition
        ok, st = request_transition(self.node, "/controller", "configure")
        if not ok:
            raise RuntimeError(f"controller configure failed (lifecycle state {st}); see its log")
        t0 = time.monotonic()
        while self.traj_pub.get_subscription_count() == 0:
            if time.monotonic() - t0 > 20.0:
                raise RuntimeError("the configured controller has no trajectory subscription")
            self.spin(0.1)
        for topic in ("/delta/servo/samples", "/controller/reference"):    # the recorder's, in the graph
            while self.node.count_subscribers(topic) == 0:
                if time.monotonic() - t0 > 20.0:
                    raise RuntimeError(f"the bag recorder has not subscribed to {topic}; see its log")
                self.spin(0.1)
        self.spin(settle)         # matched late, the recorder missed up to 3.4 % of the 5 kHz topics
        # the graph shows the recorder's subscription before the publisher's side has matched it: on
        # a loaded host that took over 1.5 s more (the bag began 406 samples messages after the first
        # command); a topic the recorder has taken a message of has matched both ways
        t0 = time.monotonic()
        for topic in heard:
            while f"[record] receiving {topic}\n" not in recorder.log():
                if not recorder.alive() or time.monotonic() - t0 > 20.0:
                    raise RuntimeError(f"the bag recorder receives nothing on {topic}; see its log")
                self.spin(0.1)
        t0 = time.monotonic()
        while True:
            ok, st = request_transition(self.node, "/controller", "activate")
            if ok:
                return f"/controller {st}: {self.states[-1]['reason'] if self.states else ''}"
            if time.monotonic() - t0 > 20.0:
                why = self.states[-1]["reason"] if self.states else "see its log"
                raise RuntimeError(f"controller activate refused: {why}")
            self.spin(0.5)                   # e.g. no feedback yet

    def run(self, label: str, send, timeout: float = 60.0) -> tuple[str, str]:
        """Send a target and wait until the controller has tracked it, holds again and has
        checked its goal: (the status line, the TrajectoryResult)."""
        self.mark_pub.publish(self._String(data=label))
        self.spin(0.05)
        n0 = len(self.states)
        send()
        t0 = time.monotonic()
        tracking = False
        while time.monotonic() - t0 < timeout:
            self.spin(0.05)
            for s in self.states[n0:]:
                line = f"{s['state']}: {s['reason']}"
                if s["event"] == "rejected" or s["state"] == "FAULT":
                    raise RuntimeError(f"{label}: {line}")
                if s["event"] != "transition":
                    continue
                if s["state"] == "TRACKING":
                    tracking = True
                elif tracking and s["state"] == "HOLD" and s.get("result"):
                    return line, s["result"]      # at rest again, its goal checked
            n0 = len(self.states)
        last = self.states[-1:] and f"{self.states[-1]['state']}: {self.states[-1]['reason']}"
        raise RuntimeError(f"{label}: no completion within {timeout} s (last state {last!r})")

    def goal(self, p) -> None:
        m = self._Point()
        m.header.frame_id = "delta_base"
        m.point.x, m.point.y, m.point.z = (float(x) for x in p)
        self.goal_pub.publish(m)

    def trajectory(self, traj, rate: float = 1000.0, max_points: int = CONTROLLER_DEFAULTS["max_points"]) -> None:
        """Sampled at `rate`, or sparser where that would exceed the controller's max_points
        (the controller interpolates between points)."""
        from ..ros.plumbing.msgs import cartesian_trajectory_msg
        rate = min(rate, (max_points - 1) / max(traj.duration, 1e-9))
        t, p, v, a = traj.sample_uniform(rate)
        self.traj_pub.publish(cartesian_trajectory_msg(t, p, v, a))


def plan(cycles: int, quick: bool):
    from ..control.trajectory import LineTrajectory, SCurve, paper_line, pick_and_place
    P_home = (0.0, 0.0, 0.32)
    # 15 g: a jerk-limited 0.5 m line at 147 m/s^2 (8 m/s peak, 20 000 m/s^3)
    s_curve = LineTrajectory(np.array([-0.25, 0.0, 0.32]), np.array([0.25, 0.0, 0.32]),
                             SCurve(0.5, 8.0, 147.0, 20000.0))
    segs = [("line x, 7 m/s", paper_line("x", center=P_home)),
            ("line y, 7 m/s", paper_line("y", center=P_home)),
            ("S-curve 15 g, 8 m/s", s_curve)]
    segs.append((f"pick-and-place x{cycles}", pick_and_place(center=(0.0, 0.0, 0.40), cycles=cycles)))
    if quick:
        segs = segs[:1] + segs[3:]
    return segs


def _count(pattern: str, text: str) -> int:
    m = re.findall(pattern, text)
    return int(m[-1]) if m else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="delta-control demo", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["realtime", "lockstep"], default="realtime")
    ap.add_argument("--servo-link", choices=["in_process", "topics"], default="in_process",
                    help="in_process: the servo and the controller in one process (bringup); topics: two processes "
                         "over DDS (default %(default)s)")
    ap.add_argument("--out", default="out")
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="x line + one cycle only (for tests)")
    ap.add_argument("--controller-mode", default="pid_ff", choices=["pid", "pid_ff", "computed_torque"])
    ap.add_argument("--spin-margin-us", type=float, default=None, help="override the servo's loop.spin_margin_us")
    ap.add_argument("--pace", type=int, default=DEFAULT_PACE,
                    help="realtime: the sim waits while the newest command is older than this many periods "
                         "(0 = never, like hardware: a starved controller then leaves the drives on the last torque; "
                         "unpaced soak minutes on this 2-core host: 6.3-10.3 mm RMS, 128-239 mm max; default %(default)s)")
    ap.add_argument("--thread-priorities", default=",".join(map(str, DEFAULT_THREAD_PRIORITIES)),
                    metavar="SERVO,CONTROLLER,RECORDER",
                    help="realtime: SCHED_FIFO priorities of the servo's loop, the controller's loop and the "
                         "recorder's writer (their DDS receive threads one above; the servo must be highest); "
                         "0,0,0 = normal scheduling, as the nodes' own defaults; a host that refuses FIFO gets a "
                         "warning and normal scheduling (default %(default)s)")
    ap.add_argument("--timeout-ms", type=float, default=None,
                    help="override the controller's feedback_timeout and the servo's pace_timeout (the wall-time watchdogs)")
    args = ap.parse_args(argv)
    import math
    try:
        prio = [int(x) for x in args.thread_priorities.split(",")]
        if len(prio) != 3 or not all(0 <= x <= 98 for x in prio):
            raise ValueError
    except ValueError:
        ap.error(f"--thread-priorities {args.thread_priorities!r}: three integers in [0, 98], e.g. 50,40,30")
    if prio[0] and not (prio[0] > prio[1] and prio[0] > prio[2]):
        ap.error(f"--thread-priorities {args.thread_priorities}: the servo's must be the highest "
                 "(the controller and the recorder answer it)")
    for name, val, lo, hi in (("--cycles", args.cycles, 1, 1000), ("--pace", args.pace, 0, 1000),
                              ("--timeout-ms", args.timeout_ms, 1.0, 10000.0),
                              ("--spin-margin-us", args.spin_margin_us, 0.0, 200.0)):
        if val is not None and not (math.isfinite(val) and lo <= val <= hi):
            ap.error(f"{name} {val:g}: must be finite and in [{lo:g}, {hi:g}]")
    import os

    import rclpy
    from .launch import Proc, bringup_cmd, config, ros_env, start_node
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    env = ros_env(int(os.environ.get("ROS_DOMAIN_ID", "63")))
    os.environ.update(env)
    logs = out / "logs"
    lock = args.mode == "lockstep"
    composed = args.servo_link == "in_process"
    say(f"mode {args.mode}, controller {args.controller_mode}, "
        f"{'servo and controller in one process' if composed else 'servo and controller in two processes'}; "
        f"logs in {logs}, bag in {bag}")
    overrides_s = {"mode": args.mode, "autostart": True}      # the drives' node: up and active at start
    if args.mode == "realtime" and args.pace:
        overrides_s["pace_to_commands"] = args.pace
    overrides_c = {"loop_mode": args.mode, "mode": args.controller_mode, "servo_link": args.servo_link}
    rec_prio = []
    if args.mode == "realtime":
        overrides_s["loop.thread_priority"], overrides_c["loop.thread_priority"] = prio[0], prio[1]
        rec_prio = ["--priority", str(prio[2])]
    # the watchdogs are the shipped ones (config/*.yaml), measured to hold here (make soak)
    timeout_ms = args.timeout_ms
    spin = args.spin_margin_us
    if timeout_ms is not None:
        overrides_s["pace_timeout"] = overrides_c["feedback_timeout"] = timeout_ms / 1e3
    if spin is not None:
        overrides_s["loop.spin_margin_us"] = spin
    empty_rtf = None
    if args.mode == "realtime":
        # the host's own limit in this run: the servo's deadline loop with no work, 2 s
        from ..control.rt_loop import LoopOptions, empty_loop_baseline
        from ..sim.servo_params import DEFAULTS as S
        st = empty_loop_baseline(1.0 / S["rate"], 2.0, LoopOptions(
            spin_margin_us=S["loop.spin_margin_us"], fifo_spin_margin_us=S["loop.fifo_spin_margin_us"],
            sched_fifo=prio[0], gc_mode="default"))
        empty_rtf = st["rate_hz"] / st["target_hz"]
        say(f"empty 5 kHz deadline loop on this host now: {st['rate_hz']:.0f} Hz (real-time factor {empty_rtf:.2f})")
    # Ctrl-C / SIGTERM: our own handling (rclpy's would pull the context away mid-spin)
    from rclpy.signals import SignalHandlerOptions

    def _interrupt(*_):
        raise KeyboardInterrupt
    for s in (signal.SIGINT, signal.SIGTERM):        # SIGINT too: a shell starts background jobs with it ignored
        signal.signal(s, _interrupt)
    rclpy.init(args=["delta_demo"], signal_handler_options=SignalHandlerOptions.NO)
    procs = []
    interrupted = False
    code = 0
    done_segments, results = [], {}
    client = None
    try:
        # every process starts inside try/finally: whatever fails, they are all stopped
        procs.append(Proc("bag_recorder", [sys.executable, "-m", "delta_control.tools.bag_recorder", "-o", str(bag),
                                           "--stats", str(out / "recorder_counts.json"), *rec_prio], env, logs))
        if composed:
            procs.append(Proc("bringup", bringup_cmd(overrides_s, overrides_c), env, logs))
        else:
            procs.append(start_node("mujoco_servo", "servo.node", logs, env, [config("servo.yaml")], overrides_s))
            procs.append(start_node("controller", "controller.node", logs, env, [config("controller.yaml")],
                                    overrides_c))
        client = Client()
        say("waiting for the nodes ...")
        client.wait_ready(procs)
        client.spin(0.5)
        # (in lockstep the sim stands still until commands come: only its feedback is republished)
        heard = ("/delta/servo/samples",) if composed and not lock else ("/delta/servo/joint_feedback",)
        say(f"lifecycle: {client.bring_up(1.0 if lock else 1.5, procs[0], heard)}")   # the recorder matches meanwhile
        client.spin(0.3)
        for label, traj in plan(args.cycles, args.quick):
            p0 = traj.sample(np.array([0.0]))[0][0]
            say(f"{label}: moving to its start {np.round(p0, 4).tolist()} m")
            client.run(f"approach to {label}", lambda: client.goal(p0))
            client.spin(0.1)
            say(f"{label}: {traj.duration:.3f} s ...")
            line, result = client.run(label, lambda: client.trajectory(traj))
            say(f"{label}: {result} ({line})")
            results[label] = result
            done_segments.append(label)
            client.spin(0.2)
        say("all segments done; collecting statistics")
        client.spin(1.2)                              # one more /diagnostics round
    except KeyboardInterrupt:
        interrupted = True
        say("interrupted: stopping every process (the bag is still closed)")
    except RuntimeError as e:
        code = 1
        say(f"FAILED: {e}")
    finally:
        for p in procs[:0:-1]:                         # the publishers first (controller, servo) ...
            p.stop(signal.SIGINT, timeout=20.0)        # a controlled stop, then what is queued leaves
        time.sleep(0.3)
        if procs:
            procs[0].stop(signal.SIGINT, timeout=30.0)  # ... then the recorder closes the bag
        try:                                           # our node last: a node leaving the graph made the
            if client is not None:                     # recorder miss 265 ms of the 5 kHz topics
                client.node.destroy_node()
            rclpy.shutdown()
        except Exception:
            pass
    if interrupted:
        return 130
    cl, sl = procs[-1].log(), procs[1].log()
    published_cmd = _count(r"(\d+) commands published", cl)
    published_fb = _count(r"\((\d+) after the first command\)", sl)
    counts = json.loads((out / "recorder_counts.json").read_text()) if (out / "recorder_counts.json").exists() else {}
    extra = {"mode": args.mode, "controller_mode": args.controller_mode, "servo_link": args.servo_link,
             "segments_completed": done_segments, "trajectory_results": results}
    if composed:
        extra["samples_messages_published"] = _count(r"(\d+) samples messages published", sl)
        extra["samples_periods_published"] = _count(r"(\d+) periods from the first command", sl)
        extra["samples_messages_from_first_command"] = _count(r"s, in (\d+) samples messages", sl)
        m = re.findall(r"periods from the first command at ([0-9.]+) s", sl)
        extra["first_command_sim_time_s"] = float(m[-1]) if m else 0.0
    else:
        extra.update({"effort_command_published": published_cmd,
                      "effort_command_recorded": counts.get("/delta/servo/effort_command", 0),
                      "joint_feedback_published_after_first_command": published_fb})
    # feedback recorded after the first command (the recorder saw the early ones too)
    (out / "demo_extra.json").write_text(json.dumps(extra))
    if not bag.exists():
        say("no bag was written; see the recorder log")
        return 1
    from . import report
    rc = report.main([str(bag), "--out", str(out), "--extra", str(out / "demo_extra.json")])
    if not (out / "summary.json").exists():
        say(f"the report could not be made (see above; the recorder's log: {logs / 'bag_recorder.log'})")
        return 1
    s = json.loads((out / "summary.json").read_text())
    if composed:
        # every servo period is one row of /delta/servo/samples
        n_msgs, n_periods, gaps, per = _samples_in_bag(bag, extra["first_command_sim_time_s"])
        s["bag_messages_published"] = extra["samples_messages_from_first_command"]   # (counted by the servo)
        s["bag_messages_recorded"] = n_msgs
        s["samples_periods_recorded"], s["samples_gaps"] = n_periods, gaps
        s["samples_periods_published"] = extra["samples_periods_published"]
    else:
        fb_rec = _feedback_after_first_command(bag)
        s["joint_feedback_recorded_after_first_command"] = fb_rec
        s["bag_messages_published"] = published_cmd + published_fb
        s["bag_messages_recorded"] = s["effort_command_recorded"] + fb_rec
    rtf = s.get("servo", {}).get("real_time_factor")
    if empty_rtf and isinstance(rtf, (int, float)):
        s["empty_loop_real_time_factor"] = empty_rtf
        s["servo_rtf_vs_empty_loop"] = rtf / empty_rtf
    (out / "summary.json").write_text(json.dumps(s, indent=2, default=str))
    from .report import markdown
    (out / "summary.md").write_text(markdown(s) + "\n")
    if composed:
        say(f"every 5 kHz period: /delta/servo/samples: {s['samples_periods_recorded']} of the "
            f"{s['samples_periods_published']} periods from the first command recorded ({s['samples_gaps']} gaps); "
            f"messages published {s['bag_messages_published']}, recorded {s['bag_messages_recorded']}")
    else:
        say(f"5 kHz topics: published {s['bag_messages_published']}, recorded {s['bag_messages_recorded']} "
            f"(effort_command {published_cmd} / {s['effort_command_recorded']}, joint_feedback after the first "
            f"command {published_fb} / {fb_rec})")
    if "servo_rtf_vs_empty_loop" in s:
        say(f"servo real-time factor {s['servo']['real_time_factor']:.2f} = {s['servo_rtf_vs_empty_loop']:.2f} of the "
            f"empty loop's {empty_rtf:.2f}; {s['fresh_periods_pct']:.1f} % of the periods answered "
            + ("in the period (in process)" if composed else "the previous feedback"))
    say(f"summary: {out / 'summary.md'}, plots in {out}")
    return code or rc


def _samples_in_bag(bag: Path, t_from: float = 0.0) -> tuple[int, int, int, int]:
    """(messages, periods, gaps - all from sim time t_from on - and periods per message) of
    /delta/servo/samples in a bag: each
    row is one servo period, stamped with its sim time; a gap is a missing period between t_from
    and the last recorded one."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    t_all = []
    n, per = 0, 1
    with AnyReader([bag], default_typestore=ts) as r:
        conns = [c for c in r.connections if c.topic == "/delta/servo/samples"]
        for c, _t, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            width = m.layout.dim[1].stride if len(m.layout.dim) > 1 else 13
            t = np.asarray(m.data).reshape(-1, width)[:, 0]
            per = max(per, len(t))                      # (the last message may be a partial batch)
            t_all.extend(t.tolist())
            n += bool(t[-1] >= t_from - 1e-9)          # messages from the first command on
    if not t_all:
        return n, 0, 0, per
    steps = np.unique(np.round(np.asarray(t_all) / 2e-4).astype(np.int64))
    first = int(round(t_from / 2e-4))
    steps = steps[steps >= first]
    if not len(steps):
        return n, 0, 0, per
    return n, len(steps), int(steps[-1] - min(first, steps[0]) + 1 - len(steps)), per


def _feedback_after_first_command(bag: Path) -> int:
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        if "/delta/servo/effort_command" not in conns or "/delta/servo/joint_feedback" not in conns:
            return 0
        first = None
        for c, t, _ in r.messages(connections=[conns["/delta/servo/effort_command"]]):
            first = t
            break
        if first is None:
            return 0
        return sum(1 for _c, t, _ in r.messages(connections=[conns["/delta/servo/joint_feedback"]]) if t >= first)


if __name__ == "__main__":
    sys.exit(main())
