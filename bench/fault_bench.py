"""Fault injection in realtime with the default 10 ms watchdogs: what was detected, how fast
(wall time from injection to the latched fault), what the system did.  The pass/fail versions
of these cases are tests (test_nodes.py, test_control.py, test_workflow.py) in lockstep."""
import shutil
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.launch import config, ros_env, start_node
from delta_control.msgs import cartesian_trajectory_msg
from delta_control.trajectory import paper_line

from .common import table
from .loop_bench import Client, f


def rig(domain):
    tmp = Path(tempfile.mkdtemp(prefix="delta_fault_"))
    env = ros_env(domain)
    servo = start_node("servo", "mujoco_servo_node", tmp, env, [config("servo.yaml")], {"diagnostics_rate": 20.0})
    ctrl = start_node("controller", "controller_node", tmp, env, [config("controller.yaml")], {"diagnostics_rate": 20.0})
    c = Client(domain)
    c.wait(lambda: c.enable.service_is_ready() and c.traj.get_subscription_count() > 0, 30)
    c.spin(1.0)
    fut = c.enable.call_async(c.SetBool.Request(data=True))
    c.wait(fut.done, 10)
    c.spin(0.5)
    return tmp, env, servo, ctrl, c


def teardown(tmp, procs, c):
    c.close()
    for p in procs:
        p.stop(signal.SIGINT, timeout=15)
    shutil.rmtree(tmp, ignore_errors=True)


def run():
    rows = []
    # 1. servo killed mid-trajectory
    tmp, env, servo, ctrl, c = rig(160)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
    c.spin(0.3)
    t_kill = time.time()
    servo.kill()
    c.wait(lambda: f(c.diag.get("delta_control: controller", {}), "fault_wall_time", 0) > 0, 5)
    tf = f(c.diag.get("delta_control: controller", {}), "fault_wall_time", 0)
    st = c.diag.get("delta_control: controller", {}).get("state")
    reason = c.diag.get("delta_control: controller", {}).get("reason", "")
    rows.append(("servo node SIGKILLed mid-trajectory", "kill -9", f"{1e3 * (tf - t_kill):.1f} ms" if tf else "not detected",
                 f"controller {st}: {reason[:70]}", "nothing moves (no drives)"))
    teardown(tmp, [ctrl], c)
    # 2. controller killed while holding
    tmp, env, servo, ctrl, c = rig(161)
    t_kill = time.time()
    ctrl.kill()
    c.wait(lambda: f(c.diag.get("delta_control: servo drives", {}), "fault_wall_time", 0) > 0, 5)
    d = c.diag.get("delta_control: servo drives", {})
    tf = f(d, "fault_wall_time", 0)
    rows.append(("controller SIGKILLed while holding", "kill -9", f"{1e3 * (tf - t_kill):.1f} ms" if tf else "not detected",
                 f"drives {d.get('state')}, brake engaged {d.get('brake_engaged')}: {d.get('fault_reason', '')[:60]}",
                 "arms held by the brakes"))
    teardown(tmp, [servo], c)
    # 3. a burst of 1000 trajectories in one second, every other one invalid
    tmp, env, servo, ctrl, c = rig(162)
    c.spin(0.5)
    d0 = dict(c.diag.get("delta_control: controller", {}))
    good = paper_line("x").sample_uniform(100)
    bad_p = good[1].copy(); bad_p[5, 0] = np.nan
    msgs = [cartesian_trajectory_msg(good[0], good[1], good[2], good[3]),
            cartesian_trajectory_msg(good[0], bad_p, good[2], good[3])]
    t0 = time.monotonic()
    for k in range(1000):
        c.traj.publish(msgs[k % 2])
        c.ex.spin_once(timeout_sec=0)
        time.sleep(max(0.0, t0 + (k + 1) / 1000 - time.monotonic()))
    c.spin(3.0)
    d1 = dict(c.diag.get("delta_control: controller", {}))
    acc = f(d1, "trajectories_accepted") - f(d0, "trajectories_accepted")
    rej = f(d1, "trajectories_rejected") - f(d0, "trajectories_rejected")
    sup = f(d1, "targets_superseded") - f(d0, "targets_superseded")
    rows.append(("burst: 1000 trajectories in 1 s (every other one with NaN)", "publisher loop at 1 kHz",
                 "each message", f"{acc:.0f} started, {rej:.0f} rejected with a reason, {sup:.0f} superseded unvalidated "
                 f"(newest wins); controller {d1.get('state')} ({d1.get('reason', '')[:50]}), PID {f(d1, 'pid_rate_hz'):.0f} Hz",
                 f"{acc + rej + sup:.0f} of 1000 reached the controller; the publisher's KEEP_LAST 10 history "
                 "overwrote the rest in DDS (latest wins); every one that arrived is accounted for"))
    teardown(tmp, [ctrl, servo], c)
    table("Fault injection in realtime (default watchdogs: feedback_timeout 10 ms, command_timeout 10 ms)",
          ["fault", "injected by", "detection", "what the system did", "what was lost"], rows)


if __name__ == "__main__":
    run()
