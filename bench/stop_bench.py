"""Supervised motion and stops in realtime, the shipped defaults (config/*.yaml: normal
scheduling, the sim paced at 6 periods) and the package's recorder on, measured from the bag:

1. the user's workflow: ten 20 mm ~/goal moves - peak joint speed, the smallest margin to a
   joint stop, the FAULTs seen; the same with the hardware-like servo (pace_to_commands 0);
2. every way to stop in the middle of the 7 m/s line: its category, the time and distance to
   rest, the peak joint deceleration and where the controller and the drives end up.

Times are sim time (the servo's clock), measured from the injection to the last period with a
joint faster than 0.05 rad/s."""
import math
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.control.trajectory import paper_line
from delta_control.model.params import DeltaParams
from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg
from delta_control.tools.launch import Proc, config, ros_env, start_node

from .common import table
from .common import Client

P = DeltaParams.default()
REST = 0.05          # rad/s
TOPICS = ["/delta/servo/joint_feedback", "/delta/servo/platform_position", "/delta/servo/drive_state",
          "/controller/state"]


class Run:
    """servo + controller + recorder on a domain of their own; the bag read back at the end."""

    def __init__(self, domain, servo=None, ctrl=None):
        self.tmp = Path(tempfile.mkdtemp(prefix="delta_stop_"))
        env = ros_env(domain)
        self.bag = self.tmp / "bag"
        self.rec = Proc("bag_recorder", [sys.executable, "-m", "delta_control.tools.bag_recorder", "-o", str(self.bag),
                                         "--topics", *TOPICS], env, self.tmp)
        self.servo = start_node("servo", "servo.node", self.tmp, env, [config("servo.yaml")],
                                {"autostart": True, **(servo or {})})
        self.ctrl = start_node("controller", "controller.node", self.tmp, env, [config("controller.yaml")], ctrl or {})
        self.c = Client(domain)
        from geometry_msgs.msg import PointStamped
        self.goal = self.c.node.create_publisher(PointStamped, "/controller/goal", 10)
        ok = self.c.bring_up()
        self.c.spin(0.5)
        if not ok:
            raise RuntimeError(f"bring-up failed: {self.c.status[-3:]}")

    def wait_status(self, prefix, n0, timeout=20.0):
        self.c.wait(lambda: any(s.startswith(prefix) for s in self.c.status[n0:]), timeout)
        return next((s for s in self.c.status[n0:] if s.startswith(prefix)), None)

    def move_to(self, p):
        from geometry_msgs.msg import PointStamped
        m = PointStamped()
        m.header.frame_id = "delta_base"
        m.point.x, m.point.y, m.point.z = (float(x) for x in p)
        n0 = len(self.c.status)
        self.goal.publish(m)
        self.wait_status("TRACKING", n0)
        return self.wait_status("HOLD: trajectory finished", n0) is not None

    def close(self):
        self.c.close()
        for p in (self.ctrl, self.servo):
            p.stop(signal.SIGINT, timeout=15)
        self.rec.stop(signal.SIGINT, timeout=15)
        data = read(self.bag)
        shutil.rmtree(self.tmp, ignore_errors=True)
        return data


def read(bag: Path) -> dict:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    fb, plat, states, drives = [], [], [], []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, t, raw in r.messages():
            m = r.deserialize(raw, conn.msgtype)
            if conn.topic == "/delta/servo/joint_feedback":
                fb.append((t * 1e-9, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, *m.position, *m.velocity))
            elif conn.topic == "/delta/servo/platform_position":
                plat.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.x, m.point.y, m.point.z))
            elif conn.topic == "/controller/state":
                v = {kv.key: kv.value for kv in m.values}
                if v.get("event") == "transition":       # (a rejection or notice repeats the state it was queued in)
                    states.append((t * 1e-9, v["state"], v["reason"]))
            else:
                v = {kv.key: kv.value for kv in m.values}
                drives.append((t * 1e-9, v["state"], v.get("fault_reason", ""), v.get("brake_engaged")))
    fb = np.array(fb)
    o = np.argsort(fb[:, 1])
    return {"fb": fb[o], "plat": np.array(plat), "states": states, "drives": drives}


def motion(d, t_inj_wall=None):
    """Peak speed, smallest margin to a stop, and (after an injection) the stop's figures."""
    fb = d["fb"]
    q, v = fb[:, 2:5], fb[:, 5:8]
    out = {"peak_speed": float(np.abs(v).max()),
           "margin": float(min((q - P.theta_min).min(), (P.theta_max - q).min())),
           "faults": sum(1 for _, s, _ in d["states"] if s == "FAULT"),
           "first_fault": next((r for _, s, r in d["states"] if s == "FAULT" or r.endswith("(FAULT)")), "")}
    if t_inj_wall is None:
        return out
    i0 = int(np.searchsorted(fb[:, 0], t_inj_wall))
    t_inj = fb[i0, 1]
    sp = np.abs(v[i0:]).max(axis=1)
    moving = np.flatnonzero(sp > REST)
    i_rest = i0 + (moving[-1] + 1 if len(moving) else 0)
    i_rest = min(i_rest, len(fb) - 1)
    t_rest = fb[i_rest, 1]
    pl = d["plat"]
    seg = pl[(pl[:, 0] >= t_inj) & (pl[:, 0] <= t_rest + 1e-9), 1:]
    dist = float(np.linalg.norm(np.diff(seg, axis=0), axis=1).sum()) if len(seg) > 1 else 0.0
    # joint deceleration over 1 ms (5 periods) of the drives' velocity estimate
    t = fb[i0:i_rest + 1, 1]
    vv = v[i0:i_rest + 1]
    k = 5
    if len(t) > k:
        acc = np.abs(vv[k:] - vv[:-k]) / np.maximum(t[k:] - t[:-k], 1e-6)[:, None]
        peak_dec = float(acc.max())
    else:
        peak_dec = 0.0
    out.update(stop_time=t_rest - t_inj, stop_dist=dist, peak_dec=peak_dec, speed_at=float(np.abs(v[i0]).max()))
    return out


def final_states(d):
    c = d["states"][-1] if d["states"] else (0, "?", "")
    r = d["drives"][-1] if d["drives"] else (0, "?", "", "?")
    return f"controller {c[1]}", f"drives {r[1]}, brakes {'on' if r[3] == 'True' else 'off'}"


def workflow(domain, servo):
    run = Run(domain, servo)
    home = np.array(P.home)
    steps = [(0.02, 0, 0), (0, 0.02, 0), (-0.02, 0, 0), (0, -0.02, 0), (0, 0, 0.02)] * 2
    ok = 0
    p = home.copy()
    for s in steps:
        p = home + np.array(s)
        ok += run.move_to(p)
    d = run.close()
    return ok, motion(d)


def inject_case(domain, label, category, inject, prepare=None):
    run = Run(domain)
    ready = prepare(run) if prepare else None
    tr = paper_line("x", center=P.home)
    t, p, v, a = tr.sample_uniform(1000)
    run.move_to(p[0])
    run.c.spin(0.3)
    n0 = len(run.c.status)
    run.c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
    run.wait_status("TRACKING: tracking", n0)
    run.c.spin(0.08)
    t_inj = time.time()
    inject(run, ready) if prepare else inject(run)
    run.c.spin(3.0)
    d = run.close()
    m = motion(d, t_inj)
    c, r = final_states(d)
    if "SIGKILL" in label:
        c = f"controller killed (last reported {c.split()[-1]})"
    return (label, category, f"{m['speed_at']:.1f}", f"{1e3 * m['stop_time']:.1f}", f"{1e3 * m['stop_dist']:.1f}",
            f"{m['peak_dec']:.0f}", f"{m['margin']:.2f}", c, r, (m["first_fault"] or "-")[:90])


def _enable_client(run):
    from std_srvs.srv import SetBool
    cli = run.c.node.create_client(SetBool, "/delta/servo/enable")
    run.c.wait(cli.service_is_ready, 10.0)
    return cli


def _disable(run, cli):
    from std_srvs.srv import SetBool
    fut = cli.call_async(SetBool.Request(data=False))
    run.c.wait(fut.done, 5.0)


def _stall(run):
    run.ctrl.p.send_signal(signal.SIGSTOP)
    time.sleep(1.0)
    run.ctrl.p.send_signal(signal.SIGCONT)


CASES = [
    ("deactivate (ros2 lifecycle set /controller deactivate)", "1: on the path, then drives off",
     lambda run: run.c.transition("deactivate")),
    ("SIGINT to the controller (Ctrl-C)", "1: on the path, then drives off", lambda run: run.ctrl.p.send_signal(signal.SIGINT)),
    ("SIGTERM to the controller", "1: on the path, then drives off", lambda run: run.ctrl.p.send_signal(signal.SIGTERM)),
    ("drives disabled by another node (/delta/servo/enable false)", "the drives' quick stop", _disable, _enable_client),
    ("controller SIGKILLed", "the drives' quick stop (command timeout)", lambda run: run.ctrl.kill()),
    ("controller stopped 1 s (SIGSTOP: a starved loop)", "sim paced; the drives' quick stop after pace_timeout",
     _stall),
]


def run():
    rows = []
    for i, (name, servo) in enumerate((("shipped defaults (paced at 6 periods)", {}),
                                       ("hardware-like servo (pace_to_commands 0)", {"pace_to_commands": 0}))):
        ok, m = workflow(170 + i, servo)
        rows.append((name, f"{ok} / 10", f"{m['peak_speed']:.2f}", f"{m['margin']:.3f}", m["faults"],
                     (m["first_fault"] or "-")[:110]))
    table("Ten 20 mm ~/goal moves, realtime, recorder on, normal scheduling",
          ["servo", "moves finished", "peak joint speed rad/s", "smallest margin to a joint stop rad", "FAULTs",
           "first fault"], rows)
    rows = [inject_case(180 + i, *case) for i, case in enumerate(CASES)]
    table("Stops in the middle of the 7 m/s line (realtime, shipped defaults, recorder on; sim time)",
          ["stop", "category / who stops the arm", "joint speed at the stop rad/s", "time to rest ms",
           "platform path to rest mm", "peak joint deceleration rad/s^2", "margin to a joint stop rad",
           "controller", "drives", "first FAULT reason"], rows)


if __name__ == "__main__":
    run()
