"""Helpers for tests that start the package's nodes as processes (own ROS_DOMAIN_ID each)."""
import itertools
import os
import time
from pathlib import Path

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile

from delta_control.tools.launch import Proc, bringup_cmd, config, ros_env, start_node

_domain = itertools.count(int(os.environ.get("DELTA_TEST_DOMAIN_BASE", "120")) + (os.getpid() % 20) * 5)


class RosRig:
    """Nodes as processes plus an in-test client node; everything on a private domain."""

    def __init__(self, tmp_path: Path):
        self.domain = next(_domain) % 200 + 20
        self.env = ros_env(self.domain)
        self.logs = tmp_path / "logs"
        self.procs = []
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node("test_client", context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.status = []
        from std_msgs.msg import String
        self.node.create_subscription(String, "/controller/status", lambda m: self.status.append(m.data),
                                      QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.diag = {}
        self.diag_count = {}
        self._clients = {}
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}
            self.diag_count[st.name] = self.diag_count.get(st.name, 0) + 1

    def start(self, name, module, files=(), **overrides):
        p = start_node(name, module, self.logs, self.env, [config(f) for f in files], overrides)
        self.procs.append(p)
        return p

    def start_bringup(self, name="bringup", servo=None, controller=None):
        """The servo and the controller in one process (ros/bringup.py), node-prefixed overrides."""
        p = Proc(name, bringup_cmd(servo, controller), self.env, self.logs)
        self.procs.append(p)
        return p

    def observe(self, seconds, what: str):
        """Let `seconds` pass on purpose, spinning: a window in which `what` must (not) happen,
        asserted after it (absence can only be shown by waiting).  Every other wait is for a
        condition (:meth:`wait`)."""
        assert what
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.02)

    def wait_last_status(self, prefix, timeout=10.0):
        """Until the newest ~/status line starts with prefix (the controller settled there)."""
        self.wait(lambda: self.status and self.status[-1].startswith(prefix), timeout, f"the status to settle at {prefix!r}")

    def wait_new_diagnostics(self, name, n=2, timeout=10.0):
        """Until `n` more /diagnostics arrays of status `name` came (what they say is now's)."""
        c0 = self.diag_count.get(name, 0)
        self.wait(lambda: self.diag_count.get(name, 0) >= c0 + n, timeout, f"{n} new diagnostics of {name!r}")

    def wait(self, cond, timeout, what):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if cond():
                return
            self.ex.spin_once(timeout_sec=0.02)
        logs = "\n".join(f"--- {p.name}\n{p.log()[-1500:]}" for p in self.procs)
        raise AssertionError(f"timed out waiting for {what}\n{logs}")

    def call(self, srv_type, name, req, timeout=20.0, every=None):
        """Call a service; the request is sent again once if no answer came in half the time
        (or, `every` s given, every `every` s: for requests that may be repeated, as a query).
        A request sent just after discovery can be lost, and a killed node's server lingers in
        the graph for a while, so `service_is_ready` can be true before the live server matched."""
        cli = self.client(srv_type, name, timeout)
        t_end = time.monotonic() + timeout
        step = timeout / 2 if every is None else every
        sent = 0
        while True:
            fut = cli.call_async(req)
            sent += 1
            t_next = min(t_end, time.monotonic() + step)
            while not fut.done() and time.monotonic() < t_next:
                self.ex.spin_once(timeout_sec=0.02)
            if fut.done() or time.monotonic() >= t_end:
                break
            cli.remove_pending_request(fut)
        if not fut.done():
            self.wait(fut.done, 0.1, f"answer from {name} (sent {sent} times)")
        return fut.result()

    def await_restarted(self, node, timeout=60.0) -> str:
        """After /node was killed and started again: until the new process answers (get_state,
        asked every 2 s: the killed one's server lingers in the graph and a request can reach
        only it until the new one has matched); its lifecycle state."""
        from lifecycle_msgs.srv import GetState
        return self.call(GetState, f"/{node}/get_state", GetState.Request(), timeout, every=2.0).current_state.label

    def client(self, srv_type, name, timeout=20.0):
        """A client of `name`, matched (kept: later calls do not wait for discovery again)."""
        cli = self._clients.get(name)
        if cli is None:
            cli = self._clients[name] = self.node.create_client(srv_type, name)
        self.wait(cli.service_is_ready, timeout, f"service {name}")
        return cli

    def transition(self, node, label, timeout=60.0) -> bool:
        """A lifecycle transition of /node by its label (as `ros2 lifecycle set`): its success."""
        from lifecycle_msgs.srv import ChangeState
        req = ChangeState.Request()
        req.transition.label = label
        return self.call(ChangeState, f"/{node}/change_state", req, timeout).success

    def lifecycle_state(self, node) -> str:
        from lifecycle_msgs.srv import GetState
        return self.call(GetState, f"/{node}/get_state", GetState.Request()).current_state.label

    def publisher(self, msg_type, topic, depth=10):
        return self.node.create_publisher(msg_type, topic, depth)

    def expect_rejections(self, pub, cases, state="HOLD"):
        """Publish each (message, why): each must be rejected with `why` in the reason while the
        controller stays in `state`."""
        for msg, why in cases:
            n0 = len(self.status)
            pub.publish(msg)
            self.wait(lambda: any("rejected" in x for x in self.status[n0:]), 10, f"rejection ({why})")
            line = next(x for x in self.status[n0:] if "rejected" in x)
            assert why in line and line.startswith(state), line

    def wait_status(self, prefix, timeout=30.0, start=0):
        self.wait(lambda: any(s.startswith(prefix) for s in self.status[start:]), timeout, f"status {prefix!r}")
        return next(s for s in self.status[start:] if s.startswith(prefix))

    def close(self):
        for p in self.procs:
            p.stop()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


REPO = Path(__file__).resolve().parents[1]


def install_env(install: Path, domain: int) -> dict:
    """The environment of a sourced colcon workspace (install/setup.bash): its share directory on
    AMENT_PREFIX_PATH, its site-packages first on PYTHONPATH, its executables on PATH."""
    import sys
    prefix = install / "delta_control"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = ros_env(domain)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), sys.prefix, env.get("AMENT_PREFIX_PATH", "")]).rstrip(os.pathsep)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PATH"] = os.pathsep.join([str(prefix / "lib" / "delta_control"), str(Path(sys.executable).parent), env["PATH"]])
    return env


class Launch(Proc):
    """`ros2 launch delta_control delta_control.launch.py ARG:=VALUE ...` (test/run_launch.py: the
    real launch and launch_ros, as ros2launch runs them), in the rig's domain."""

    def __init__(self, rig, install: Path, name: str, **args):
        import sys
        cmd = [sys.executable, str(REPO / "test" / "run_launch.py"), "delta_control", "delta_control.launch.py",
               *(f"{k}:={str(v).lower() if isinstance(v, bool) else v}" for k, v in args.items())]
        super().__init__(name, cmd, install_env(install, rig.domain), rig.logs, cwd=rig.logs)
        rig.procs.append(self)


def run_tool(rig, install: Path, exe: str, *args, timeout: float = 120.0):
    """An executable of the installed package (as `ros2 run delta_control EXE ...`)."""
    import subprocess
    return subprocess.run([exe, *args], env=install_env(install, rig.domain), capture_output=True, text=True,
                          timeout=timeout, cwd=rig.logs)
