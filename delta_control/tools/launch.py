"""Start and stop the package's nodes as processes (what `ros2 launch` would do, for machines
without it).  Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from ..model.params import default_config_path


def ros_env(domain_id: int | None = None) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "0")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


NODE_NAMES = {"servo.node": "mujoco_servo", "controller.node": "controller"}


def _overrides(node: str, overrides: dict) -> list[str]:
    out = []
    for k, v in overrides.items():
        val = str(v).lower() if isinstance(v, bool) else str(v)
        out += ["-p", f"{node}:{k}:={val}" if node else f"{k}:={val}"]
    return out


def node_cmd(module: str, params_files=(), overrides: dict | None = None) -> list[str]:
    """Command line for a node; overrides are node-prefixed (-p node:key:=value) because a
    global -p loses to a node-specific entry of a parameter file."""
    cmd = [sys.executable, "-m", f"delta_control.ros.{module}", "--ros-args"]
    for f in (default_config_path("delta.yaml"), *params_files):
        cmd += ["--params-file", str(f)]
    return cmd + _overrides(NODE_NAMES.get(module), overrides or {})


def bringup_cmd(servo: dict | None = None, controller: dict | None = None) -> list[str]:
    """Command line for the servo and the controller in one process (ros/bringup.py), each
    with its own parameter file and node-prefixed overrides."""
    cmd = [sys.executable, "-m", "delta_control.ros.bringup", "--ros-args"]
    for f in ("delta.yaml", "servo.yaml", "controller.yaml"):
        cmd += ["--params-file", str(default_config_path(f))]
    return cmd + _overrides("mujoco_servo", servo or {}) + _overrides("controller", controller or {})


class Proc:
    def __init__(self, name: str, cmd: list[str], env: dict, log_dir: Path, cwd=None):
        self.name = name
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.p = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
                                  cwd=cwd)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 5.0) -> int:
        if self.alive():
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self._log.close()
        return self.p.returncode

    def kill(self) -> None:
        if self.alive():
            self.p.kill()
            self.p.wait()

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()


def start_node(name, module, log_dir, env, params_files=(), overrides=None) -> Proc:
    return Proc(name, node_cmd(module, params_files, overrides), env, Path(log_dir))


def config(name: str) -> Path:
    return default_config_path(name)
