"""Realtime designs side by side in one run (issue "Real time for real"):

* the empty deadline loop (the machine's own limit, spin 150 us), before and after;
* the previous design ("clocked"): a controller with its own 5 kHz deadline clock (run from a
  git worktree of the commit in DELTA_BENCH_OLD: it is no longer in the tree) and the servo
  paced to its commands (the old `make demo` settings: both spin 20 us, pace_to_commands 1);
* the feedback-driven design (now): the servo's 5 kHz loop owns time, the controller answers
  every feedback with one command, bytes on the 5 kHz topics.

Each with and without the bag recorder: servo real-time factor (sim time / wall time in the
window), fresh periods (the period's new command answers the previous period's feedback),
command lag in periods, controller answer latency (feedback taken -> command published), CPU per
process, 5 kHz messages published vs recorded, and the 7 m/s lines in realtime next to lockstep.
"""
import glob
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.tools.launch import Proc, ros_env
from delta_control.control.rt_loop import LoopOptions, empty_loop_baseline

from .common import table

SECONDS = float(os.environ.get("DELTA_BENCH_SECONDS", "8"))
REPO = Path(__file__).resolve().parents[1]
# the last commit with the clocked controller (the feedback-driven one replaced it)
OLD_COMMIT = os.environ.get("DELTA_BENCH_OLD", "7075504")
# the empty loop runs with the servo's loop settings (config/servo.yaml): spin 150 us, normal scheduling
EMPTY = LoopOptions(spin_margin_us=150.0)


def proc_cpu(pid) -> float:
    t = 0.0
    for f in glob.glob(f"/proc/{pid}/task/*/stat"):
        try:
            v = open(f).read().split(")")[1].split()
            t += (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
        except OSError:
            pass
    return t


class Client:
    def __init__(self, domain):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import String
        from std_srvs.srv import SetBool
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("bench_client", context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.diag, self.diag_t, self.status, self.err = {}, {}, [], []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        self.node.create_subscription(String, "/controller/status", lambda m: self.status.append(m.data),
                                      QoSProfile(depth=20, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.node.create_subscription(Vector3Stamped, "/controller/tracking_error",
                                      lambda m: self.err.append(math.hypot(m.vector.x, m.vector.y, m.vector.z)), 1000)
        self.traj = self.node.create_publisher(MultiDOFJointTrajectory, "/controller/cartesian_trajectory", 10)
        from lifecycle_msgs.srv import ChangeState
        self.lifecycle = self.node.create_client(ChangeState, "/controller/change_state")
        self.enable = self.node.create_client(SetBool, "/controller/enable")     # an older tree's controller
        self.SetBool = SetBool

    def _diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}
            self.diag_t[st.name] = time.monotonic()

    def transition(self, label: str, timeout: float = 30.0) -> bool:
        """A lifecycle transition of /controller (ros/lifecycle.py)."""
        from lifecycle_msgs.srv import ChangeState
        req = ChangeState.Request()
        req.transition.label = label
        fut = self.lifecycle.call_async(req)
        self.wait(fut.done, timeout)
        return fut.done() and fut.result().success

    def bring_up(self, timeout: float = 30.0) -> bool:
        """The controller up and holding: configure + activate (lifecycle), or ~/enable for an
        older tree's controller (the previous design, from the git history)."""
        if not self.wait(lambda: self.lifecycle.service_is_ready() or self.enable.service_is_ready(), timeout):
            return False
        managed = self.lifecycle.service_is_ready()
        if managed and not self.transition("configure"):
            return False
        if not self.wait(lambda: self.traj.get_subscription_count() > 0, timeout):
            return False
        self.spin(1.5)
        if managed:
            return self.transition("activate")
        fut = self.enable.call_async(self.SetBool.Request(data=True))
        self.wait(fut.done, 20)
        return fut.done() and fut.result().success

    def spin(self, s):
        t_end = time.monotonic() + s
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.02)

    def wait(self, cond, timeout):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end and not cond():
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def f(d, k, default=float("nan")):
    try:
        return float(d.get(k, default))
    except (TypeError, ValueError):
        return default


SERVO, CTRL = "delta_control: servo drives", "delta_control: controller"


def _node(tree: Path, name, module, env, logs, overrides):
    cfg = tree / "config"
    pkg = "delta_control.ros" if (tree / "delta_control" / "ros").is_dir() else "delta_control"   # an older tree is flat
    cmd = [sys.executable, "-m", f"{pkg}.{module}", "--ros-args", "--params-file", str(cfg / "delta.yaml"),
           "--params-file", str(cfg / ("servo.yaml" if "servo" in module else "controller.yaml"))]
    node = "mujoco_servo" if "servo" in module else "controller"
    for k, v in overrides.items():
        cmd += ["-p", f"{node}:{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    # cwd = the tree: `python -m` puts the working directory first on sys.path
    return Proc(name, cmd, dict(env, PYTHONPATH=str(tree)), logs, cwd=str(tree))


def _count(pattern, text):
    m = re.findall(pattern, text)
    return int(m[-1]) if m else 0


def _finished(lines) -> bool:
    """This target tracked and finished (its own TRACKING, then HOLD), or a FAULT / rejection.
    (A line that came late about the previous target - its goal check, say - does not count.)"""
    for i, s in enumerate(lines):
        if s.startswith("FAULT") or "rejected" in s:
            return True
        if s.startswith("TRACKING"):
            return any(x.startswith(("HOLD: trajectory finished", "FAULT")) for x in lines[i + 1:])
    return False


def system_run(design, tree: Path, recorder: bool, domain: int):
    """One realtime system of `design` ("clocked" | "feedback"); returns the figures."""
    tmp = Path(tempfile.mkdtemp(prefix="delta_bench_"))
    env = ros_env(domain)
    servo_ov = {"diagnostics_rate": 2.0, "autostart": True}
    ctrl_ov = {"diagnostics_rate": 2.0}
    if design == "clocked":
        servo_ov.update({"pace_to_commands": 1, "loop.spin_margin_us": 20.0})
        ctrl_ov.update({"loop.spin_margin_us": 20.0})
    rec_prio = []
    if design == "feedback-paced":                                    # make demo's settings, priorities too
        from delta_control.tools.demo import DEFAULT_PACE, DEFAULT_THREAD_PRIORITIES as PRIO
        servo_ov.update({"pace_to_commands": DEFAULT_PACE, "loop.thread_priority": PRIO[0]})
        ctrl_ov.update({"loop.thread_priority": PRIO[1]})
        rec_prio = ["--priority", str(PRIO[2])]
    procs = []
    if recorder:
        procs.append(Proc("recorder", [sys.executable, "-m", "delta_control.tools.bag_recorder", "-o", str(tmp / "bag"),
                                       "--topics", "/delta/servo/joint_feedback", "/delta/servo/effort_command",
                                       "--stats", str(tmp / "counts.json"), *rec_prio], env, tmp))
    servo = _node(REPO, "servo", "mujoco_servo_node", env, tmp, servo_ov)     # the same servo (it measures)
    ctrl = _node(tree, "controller", "controller_node", env, tmp, ctrl_ov)
    procs += [servo, ctrl]
    c = Client(domain)
    out = {"design": design, "recorder": recorder}
    try:
        if not c.bring_up():
            raise RuntimeError(f"{design}: the nodes did not come up:\n{ctrl.log()[-1500:]}\n{servo.log()[-1500:]}")
        c.spin(1.0)
        s0, t0 = dict(c.diag.get(SERVO, {})), c.diag_t.get(SERVO, time.monotonic())
        cpu0, w0 = {p.name: proc_cpu(p.p.pid) for p in procs}, time.monotonic()
        c.spin(SECONDS)
        el = time.monotonic() - w0
        out["cpu"] = {p.name: 100 * (proc_cpu(p.p.pid) - cpu0[p.name]) / el for p in procs}
        s1, t1 = dict(c.diag.get(SERVO, {})), c.diag_t.get(SERVO, time.monotonic())
        out["rtf"] = (f(s1, "sim_time_s") - f(s0, "sim_time_s")) / (t1 - t0) if t1 > t0 else float("nan")
        out["servo"], out["ctrl"] = s1, dict(c.diag.get(CTRL, {}))
        # the 7 m/s lines, realtime
        from geometry_msgs.msg import PointStamped

        from delta_control.ros.msgs import cartesian_trajectory_msg
        from delta_control.control.trajectory import paper_line
        goal = c.node.create_publisher(PointStamped, "/controller/goal", 10)
        c.spin(0.3)
        for axis in ("x", "y"):
            t, p, v, a = paper_line(axis).sample_uniform(1000)
            g = PointStamped()
            g.header.frame_id = "delta_base"
            g.point.x, g.point.y, g.point.z = (float(x) for x in p[0])
            n0 = len(c.status)
            goal.publish(g)
            c.wait(lambda: _finished(c.status[n0:]), 30)
            c.spin(0.3)
            n1, k0 = len(c.status), len(c.err)
            c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
            c.wait(lambda: _finished(c.status[n1:]), 30)
            c.spin(0.2)
            e = np.array(c.err[k0:]) * 1e3
            out[f"line_{axis}"] = (float(np.sqrt(np.mean(e ** 2))), float(e.max())) if len(e) else (math.nan, math.nan)
        out["faults"] = sum(1 for s in c.status if s.startswith("FAULT"))
    finally:
        c.close()
        for p in procs[::-1]:                 # nodes first, then the recorder closes its bag
            p.stop(signal.SIGINT, timeout=30)
    out["published"] = (_count(r"(\d+) commands published", ctrl.log())
                        + _count(r"(\d+) feedback messages published", servo.log()))
    if recorder and (tmp / "counts.json").exists():
        import json
        out["recorded"] = sum(json.loads((tmp / "counts.json").read_text()).values())
    shutil.rmtree(tmp, ignore_errors=True)
    return out


def lockstep_lines():
    """The same lines in deterministic lockstep, in one process (the reference)."""
    from delta_control.control.core import ControllerConfig, ControllerCore
    from delta_control.sim.lockstep import LockstepRunner
    from delta_control.model.robot import DeltaRobot
    from delta_control.sim.servo_sim import DeltaSim, DriveConfig
    from delta_control.control.trajectory import paper_line
    R = DeltaRobot()
    res = {}
    for axis in ("x", "y"):
        tr = paper_line(axis, center=R.params.home)
        t, p, v, a = tr.sample_uniform(1000)
        sim = DeltaSim(R.params, "full", DriveConfig(), home=p[0])
        core = ControllerCore(R, ControllerConfig())
        run = LockstepRunner(sim, core)
        run.enable()
        run.run(50)
        core.submit_cartesian(t, p, v, a, now=sim.t)
        i0 = len(run.log.t)
        run.run_until_idle(5000)
        L = run.log.arrays()
        e = np.linalg.norm(L["p"][i0:] - L["p_des"][i0:], axis=1) * 1e3
        res[axis] = (float(np.sqrt(np.mean(e ** 2))), float(e.max()))
    return res


def _worktree(commit):
    path = Path(tempfile.mkdtemp(prefix="delta_old_")) / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(path), commit],
                   check=True, capture_output=True)
    return path


def run():
    old = _worktree(OLD_COMMIT)
    try:
        base0 = empty_loop_baseline(2e-4, SECONDS, EMPTY)
        runs, dom = [], 150
        for rec in (False, True):
            for design, tree in (("clocked", old), ("feedback", REPO), ("feedback-paced", REPO)):
                runs.append(system_run(design, tree, rec, dom))
                dom += 1
        base1 = empty_loop_baseline(2e-4, SECONDS, EMPTY)
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(old)], capture_output=True)
    empty = 0.5 * (base0["rate_hz"] + base1["rate_hz"]) / 5000.0
    lock = lockstep_lines()
    rows = [("empty deadline loop (before / after)", "-", f"{base0['rate_hz'] / 5000:.2f} / {base1['rate_hz'] / 5000:.2f}",
             "1.00", "-", "-", "-", "-", "-", "-", "-")]
    names = {"clocked": "clocked controller, servo paced to every command (before)",
             "feedback": "feedback-driven, no pacing (hardware-like)",
             "feedback-paced": "feedback-driven, paced and prioritised like make demo (SCHED_FIFO 50/40/30)"}
    for r in runs:
        s, c = r["servo"], r["ctrl"]
        fresh = f(s, "fresh_periods_pct")
        lag = f"{f(s, 'command_lag_p50_periods'):.0f} / {f(s, 'command_lag_p99_periods'):.0f}"
        ans = f"{f(c, 'answer_p50_us'):.0f} / {f(c, 'answer_p99_us'):.0f}" if "answer_p50_us" in c else \
            f"({f(c, 'pid_work_p50_us'):.0f} / {f(c, 'pid_work_p99_us'):.0f} tick work)"
        cpu = " / ".join(f"{v:.0f}" for v in r["cpu"].values())
        rec = f"{r.get('recorded', 0)} / {r['published']}" if r["recorder"] else f"- / {r['published']}"
        lines = " ; ".join(f"{r[k][0]:.3f} / {r[k][1]:.3f}" for k in ("line_x", "line_y"))
        rows.append((names[r["design"]], "on" if r["recorder"] else "off", f"{r['rtf']:.2f}",
                     f"{r['rtf'] / empty:.2f}", f"{fresh:.0f} %", lag, ans, cpu, rec, lines, str(r["faults"])))
    table("Realtime designs side by side (5 kHz; real-time factor as a fraction of 5 kHz sim time per second)",
          ["design", "recorder", "servo real-time factor", "vs empty loop", "fresh periods", "command lag p50 / p99 "
           "(periods)", "answer latency p50 / p99 us", "CPU % (recorder /) servo / controller",
           "5 kHz messages recorded / published", "7 m/s lines x ; y RMS / max mm (realtime)", "faults"], rows)
    table("The same lines in lockstep (one process, deterministic)", ["line", "RMS mm", "max mm"],
          [(k, f"{v[0]:.3f}", f"{v[1]:.3f}") for k, v in lock.items()])


if __name__ == "__main__":
    run()
