"""Loop timing on this machine: the empty deadline loop (the machine's own limit) next to the
real system (servo + controller [+ bag recorder] as processes, realtime), for the loop options;
CPU per process; and the 7 m/s line tracked in realtime vs lockstep."""
import glob
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.launch import Proc, config, ros_env, start_node
from delta_control.rt_loop import LoopOptions, empty_loop_baseline

from .common import table

SECONDS = float(os.environ.get("DELTA_BENCH_SECONDS", "6"))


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
        self.diag, self.status, self.err = {}, [], []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        self.node.create_subscription(String, "/controller/status", lambda m: self.status.append(m.data),
                                      QoSProfile(depth=20, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.node.create_subscription(Vector3Stamped, "/controller/tracking_error",
                                      lambda m: self.err.append(math.hypot(m.vector.x, m.vector.y, m.vector.z)), 1000)
        self.traj = self.node.create_publisher(MultiDOFJointTrajectory, "/controller/cartesian_trajectory", 10)
        self.enable = self.node.create_client(SetBool, "/controller/enable")
        self.SetBool = SetBool

    def _diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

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


def system_run(tag, spin_us, gc_mode="freeze", recorder=False, line=False, domain=150, servo_spin_us=None,
               demo_settings=False):
    """demo_settings: the realtime demo's configuration (servo paced to commands, 250 ms watchdogs)."""
    tmp = Path(tempfile.mkdtemp(prefix="delta_bench_"))
    env = ros_env(domain)
    ov = {"loop.spin_margin_us": spin_us, "loop.gc_mode": gc_mode}
    timeout = 0.25 if demo_settings else 0.05
    servo = start_node("servo", "mujoco_servo_node", tmp, env, [config("servo.yaml")],
                       {**ov, "drive.command_timeout": timeout, "diagnostics_rate": 2.0,
                        "loop.spin_margin_us": spin_us if servo_spin_us is None else servo_spin_us,
                        **({"pace_to_commands": 1} if demo_settings else {})})
    ctrl = start_node("controller", "controller_node", tmp, env, [config("controller.yaml")],
                      {**ov, "feedback_timeout": timeout, "diagnostics_rate": 2.0})
    procs = [servo, ctrl]
    if recorder:
        procs.append(Proc("recorder", [sys.executable, "-m", "delta_control.bag_recorder", "-o", str(tmp / "bag")],
                          env, tmp))
    c = Client(domain)
    out = {"tag": tag}
    try:
        c.wait(lambda: c.enable.service_is_ready() and c.traj.get_subscription_count() > 0, 30)
        c.spin(1.0)
        fut = c.enable.call_async(c.SetBool.Request(data=True))
        c.wait(fut.done, 10)
        c.spin(1.0)
        cpu0 = {p.name: proc_cpu(p.p.pid) for p in procs}
        t0 = time.monotonic()
        if line:
            from geometry_msgs.msg import PointStamped
            from delta_control.msgs import cartesian_trajectory_msg
            from delta_control.trajectory import paper_line
            t, p, v, a = paper_line("x").sample_uniform(1000)
            goal = c.node.create_publisher(PointStamped, "/controller/goal", 10)
            c.spin(0.5)
            g = PointStamped()
            g.header.frame_id = "delta_base"
            g.point.x, g.point.y, g.point.z = (float(x) for x in p[0])
            n0 = len(c.status)
            goal.publish(g)
            c.wait(lambda: any(s.startswith(("HOLD: trajectory finished", "FAULT")) for s in c.status[n0:]), 30)
            c.spin(0.3)
            n1, k0 = len(c.status), len(c.err)
            c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
            c.wait(lambda: any(s.startswith(("HOLD: trajectory finished", "FAULT")) for s in c.status[n1:]), 30)
            e = np.array(c.err[k0:]) * 1e3
            out["line_rms_mm"] = float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")
            out["line_max_mm"] = float(e.max()) if len(e) else float("nan")
            out["ended"] = c.status[-1][:40]
        else:
            c.spin(SECONDS)
        c.spin(0.7)
        el = time.monotonic() - t0
        out["cpu"] = {p.name: 100 * (proc_cpu(p.p.pid) - cpu0[p.name]) / el for p in procs}
        out["ctrl"] = dict(c.diag.get("delta_control: controller", {}))
        out["servo"] = dict(c.diag.get("delta_control: servo drives", {}))
    finally:
        c.close()
        for p in procs[::-1]:
            p.stop(signal.SIGINT, timeout=20)
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def run():
    base0 = empty_loop_baseline(2e-4, SECONDS, LoopOptions(spin_margin_us=20.0))
    fifo = empty_loop_baseline(2e-4, 2.0, LoopOptions(spin_margin_us=20.0, sched_fifo=50))
    spin150 = empty_loop_baseline(2e-4, 2.0, LoopOptions(spin_margin_us=150.0))
    sleep0 = empty_loop_baseline(2e-4, 2.0, LoopOptions(spin_margin_us=0.0))
    runs = [system_run("controller 150 / servo 150 us", 150.0, servo_spin_us=150.0),
            system_run("controller 150 / servo 20 us (default)", 150.0, servo_spin_us=20.0),
            system_run("controller 20 / servo 20 us", 20.0, servo_spin_us=20.0),
            system_run("sleep only (both)", 0.0, servo_spin_us=0.0),
            system_run("default, gc default (no freeze)", 150.0, gc_mode="default", servo_spin_us=20.0),
            system_run("default + bag recorder", 150.0, recorder=True, servo_spin_us=20.0),
            system_run("demo settings (spin 20/20, paced) + recorder, 7 m/s line", 20.0, recorder=True, line=True,
                       servo_spin_us=20.0, demo_settings=True)]
    base1 = empty_loop_baseline(2e-4, SECONDS, LoopOptions(spin_margin_us=20.0))
    base = 0.5 * (base0["rate_hz"] + base1["rate_hz"])
    rows = [("empty loop, spin 20 us (before / after)", f"{base0['rate_hz']:.0f} / {base1['rate_hz']:.0f}", "100 %",
             f"{base0['within_50us_pct']:.1f}", f"{base0['late_p50_us']:.1f} / {base0['late_p99_us']:.0f}", "-", "-", "-",
             f"{base0['missed']}", "-", "-"),
            ("empty loop, spin 150 us", f"{spin150['rate_hz']:.0f}", f"{100 * spin150['rate_hz'] / base:.0f} %",
             f"{spin150['within_50us_pct']:.1f}", f"{spin150['late_p50_us']:.1f} / {spin150['late_p99_us']:.0f}",
             "-", "-", "-", f"{spin150['missed']}", "-", "-"),
            ("empty loop, sleep only", f"{sleep0['rate_hz']:.0f}", f"{100 * sleep0['rate_hz'] / base:.0f} %",
             f"{sleep0['within_50us_pct']:.1f}", f"{sleep0['late_p50_us']:.1f} / {sleep0['late_p99_us']:.0f}",
             "-", "-", "-", f"{sleep0['missed']}", "-", "-"),
            ("empty loop, SCHED_FIFO 50" + ("" if fifo.get("cycles") else " (refused)"), f"{fifo['rate_hz']:.0f}",
             f"{100 * fifo['rate_hz'] / base:.0f} %", f"{fifo['within_50us_pct']:.1f}",
             f"{fifo['late_p50_us']:.1f} / {fifo['late_p99_us']:.0f}", "-", "-", "-", f"{fifo['missed']}", "-", "-")]
    for r in runs:
        c, s = r["ctrl"], r["servo"]
        rows.append((r["tag"], f"{f(c, 'pid_rate_hz'):.0f}", f"{100 * f(c, 'pid_rate_hz') / base:.0f} %",
                     f"{f(c, 'pid_within_50us_pct'):.1f}",
                     f"{f(c, 'pid_late_p50_us'):.1f} / {f(c, 'pid_late_p99_us'):.0f}",
                     f"{f(c, 'pid_work_p50_us'):.0f} / {f(c, 'pid_work_p99_us'):.0f}",
                     "-" if math.isnan(f(c, 'ff_tick_p99_us')) else f"{f(c, 'ff_tick_p99_us'):.0f}",
                     f"{f(c, 'feedback_age_p50_us'):.0f} / {f(c, 'feedback_age_p99_us'):.0f}",
                     f"{f(c, 'pid_missed'):.0f}",
                     f"{f(s, 'loop_rate_hz'):.0f} ({f(s, 'loop_period_p50_us'):.0f} / {f(s, 'loop_period_p99_us'):.0f} / "
                     f"{f(s, 'loop_period_max_us'):.0f})",
                     " / ".join(f"{k} {v:.0f} %" for k, v in r["cpu"].items()) + f"; servo RTF {f(s, 'real_time_factor'):.2f}"))
    table("Realtime loops, 5 kHz target (controller's PID loop; ratio against the empty loop in the same run)",
          ["configuration", "PID rate Hz", "vs empty loop", "ticks within 50 us %", "lateness p50 / p99 us",
           "tick work p50 / p99 us", "1 kHz tick p99 us", "feedback age p50 / p99 us (sim time)", "missed deadlines",
           "servo feedback Hz (period p50 / p99 / max us)", "CPU per process; servo real-time factor"], rows)
    ln = runs[-1]
    table("The 7 m/s line (x) in realtime across processes (pid_ff, recorder running, demo settings)",
          ["RMS mm", "max mm", "ended"], [(f"{ln.get('line_rms_mm', float('nan')):.3f}",
                                           f"{ln.get('line_max_mm', float('nan')):.3f}", ln.get("ended", "?"))])


if __name__ == "__main__":
    run()
