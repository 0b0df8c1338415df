"""Helpers shared by the benchmarks: timing, tables, CPU per process, a ROS client of the nodes."""
import glob
import math
import os
import time

import numpy as np


def per_call_us(fn, n_calls=20000, batches=25):
    """Median and p99 per-call time (us) over `batches` batches of n_calls // batches calls each."""
    per = max(1, n_calls // batches)
    out = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(per):
            fn()
        out.append((time.perf_counter_ns() - t0) / per / 1e3)
    a = np.array(out)
    return float(np.median(a)), float(np.percentile(a, 99))


def table(title, header, rows):
    print(f"\n### {title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


def machine():
    return f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}"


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
        """The controller up and holding: configure, 1.5 s for a recorder to match, activate."""
        if not self.wait(self.lifecycle.service_is_ready, timeout) or not self.transition("configure"):
            return False
        if not self.wait(lambda: self.traj.get_subscription_count() > 0, timeout):
            return False
        self.spin(1.5)
        return self.transition("activate")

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


def _finished(lines) -> bool:
    """This target tracked and finished (its own TRACKING, then HOLD), or a FAULT / rejection.
    (A line that came late about the previous target - its goal check, say - does not count.)"""
    for i, s in enumerate(lines):
        if s.startswith("FAULT") or "rejected" in s:
            return True
        if s.startswith("TRACKING"):
            return any(x.startswith(("HOLD: trajectory finished", "FAULT")) for x in lines[i + 1:])
    return False
