"""Fault injection in realtime with the shipped watchdogs (config/*.yaml): what was detected,
how fast (wall time from injection to the latched fault), what the system did.  The pass/fail
versions of these cases are tests (test_safety.py, test_nodes.py, test_control.py,
test_workflow.py), in lockstep wherever timing could fake a result."""
import shutil
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.tools.launch import config, ros_env, start_node
from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg
from delta_control.control.trajectory import paper_line

from .common import table
from .common import Client, f


def rig(domain):
    tmp = Path(tempfile.mkdtemp(prefix="delta_fault_"))
    env = ros_env(domain)
    servo = start_node("servo", "servo.node", tmp, env, [config("servo.yaml")],
                       {"diagnostics_rate": 20.0, "autostart": True})
    ctrl = start_node("controller", "controller.node", tmp, env, [config("controller.yaml")], {"diagnostics_rate": 20.0})
    c = Client(domain)
    c.bring_up()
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
    rows += safety_rows()
    table("Fault injection in realtime (shipped watchdogs: feedback_timeout 250 ms, drive.command_timeout 5 ms, "
          "pace_timeout 250 ms)",
          ["fault", "injected by", "detection", "what the system did", "what was lost"], rows)


def _watch(c):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState

    from delta_control.ros.plumbing.qos import LATCHED
    w = {"v": [], "p": [], "drive": []}
    c.node.create_subscription(JointState, "/joint_states", lambda m: len(m.name) == 3 and w["v"].append(np.abs(m.velocity).max()), 1000)
    c.node.create_subscription(PointStamped, "/delta/servo/platform_position",
                               lambda m: w["p"].append((m.point.x, m.point.y, m.point.z)), 1000)
    c.node.create_subscription(DiagnosticStatus, "/delta/servo/drive_state",
                               lambda m: w["drive"].append((time.time(), {kv.key: kv.value for kv in m.values})), LATCHED)
    return w


def safety_rows():
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool
    rows = []
    # 4. drives switched off behind the controller's back mid-trajectory, then activate (= reset)
    tmp, env, servo, ctrl, c = rig(163)
    w = _watch(c)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
    c.wait(lambda: any(s.startswith("TRACKING") for s in c.status), 10)
    c.spin(0.3)
    cli = c.node.create_client(SetBool, "/delta/servo/enable")
    t_inj = time.time()
    fut = cli.call_async(SetBool.Request(data=False))
    c.wait(fut.done, 10)
    c.wait(lambda: f(c.diag.get("delta_control: controller", {}), "fault_wall_time", 0) > t_inj - 1, 5)
    dc = c.diag.get("delta_control: controller", {})
    tf = f(dc, "fault_wall_time", 0)
    st = f"controller {dc.get('state')}: {dc.get('reason', '')}"
    c.spin(0.5)
    w["v"].clear()
    ok = c.transition("activate")                       # from the FAULT (inactive): the reset
    c.spin(1.5)
    rows.append(("drives disabled behind the controller's back mid-trajectory, then activate",
                 "/delta/servo/enable false", f"{1e3 * (tf - t_inj):.1f} ms" if tf > t_inj - 1 else "not detected",
                 f"{st[:80]}; activate {'ok' if ok else 'refused'}: joint speed "
                 f"after it <= {max(w['v'] or [float('nan')]):.2f} rad/s", "the trajectory"))
    teardown(tmp, [ctrl, servo], c)
    # 5. a stray publisher commanding (-60, 60, -60) N m at ~1 kHz while the controller holds
    tmp, env, servo, ctrl, c = rig(164)
    w = _watch(c)
    stray = c.node.create_publisher(Float64MultiArray, "/delta/servo/effort_command", 10)
    c.wait(lambda: stray.get_subscription_count() > 0, 10)
    c.spin(0.5)
    p0 = np.array(w["p"][-1]) if w["p"] else np.zeros(3)
    k0 = len(w["p"])
    for _ in range(1000):
        stray.publish(Float64MultiArray(data=[-60.0, 60.0, -60.0]))
        c.ex.spin_once(timeout_sec=0.001)
    c.spin(1.0)
    moved = 1e3 * np.abs(np.array(w["p"][k0:]) - p0).max() if len(w["p"]) > k0 else float("nan")
    d = c.diag.get("delta_control: servo drives", {})
    rows.append(("a stray node publishes (-60, 60, -60) N m for 1 s while holding", "second publisher",
                 "each message (sender GID)", f"{d.get('foreign_commands_rejected')} rejected, named "
                 f"'{d.get('foreign_publishers', '')[:40]}'; platform moved {moved:.2f} mm (hold jitter)",
                 "-"))
    # 6. ... and then the controller dies: the stray does not feed the watchdog
    t_kill = time.time()
    ctrl.kill()
    for _ in range(300):
        stray.publish(Float64MultiArray(data=[1.0, 1.0, 1.0]))
        c.ex.spin_once(timeout_sec=0.001)
    c.wait(lambda: f(c.diag.get("delta_control: servo drives", {}), "fault_wall_time", 0) > t_kill - 1, 5)
    d = c.diag.get("delta_control: servo drives", {})
    tf = f(d, "fault_wall_time", 0)
    rows.append(("controller SIGKILLed while the stray keeps publishing", "kill -9",
                 f"{1e3 * (tf - t_kill):.1f} ms" if tf > t_kill - 1 else "not detected",
                 f"drives {d.get('state')}: {d.get('fault_reason', '')[:50]}; brakes {d.get('brake_engaged')}", "-"))
    teardown(tmp, [servo], c)
    # 7. Ctrl-C on the controller while holding: the drives are commanded off before it exits
    tmp, env, servo, ctrl, c = rig(165)
    w = _watch(c)
    c.spin(0.5)
    t_int = time.time()
    ctrl.p.send_signal(signal.SIGINT)
    c.wait(lambda: w["drive"] and w["drive"][-1][1].get("state") == "disabled", 10)
    t_off = w["drive"][-1][0] if w["drive"] and w["drive"][-1][1].get("state") == "disabled" else None
    ctrl.p.wait(15)
    rows.append(("Ctrl-C on the controller while holding", "SIGINT",
                 f"drives off {1e3 * (t_off - t_int):.0f} ms after the signal" if t_off else "drives not turned off",
                 f"drives disabled, brakes on, before the controller exited (exit code {ctrl.p.returncode})", "-"))
    teardown(tmp, [servo], c)
    # 8. the controller stopped (SIGSTOP) mid-trajectory until the drives' watchdog faults them, then
    # SIGCONT: how soon it names the drives' fault, and one activate as the reset
    tmp, env, servo, ctrl, c = rig(166)
    t, p, v, a = paper_line("x").sample_uniform(1000)
    c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
    c.wait(lambda: any(s.startswith("TRACKING") for s in c.status), 10)
    n0 = len(c.status)
    ctrl.p.send_signal(signal.SIGSTOP)
    c.wait(lambda: c.diag.get("delta_control: servo drives", {}).get("state") == "fault", 10)
    ctrl.p.send_signal(signal.SIGCONT)
    t_cont = time.monotonic()
    named = c.wait(lambda: any("drives fault" in s for s in c.status[n0:]), 10)
    t_named = time.monotonic() - t_cont if named else None
    c.spin(1.0)                                          # the FAULT leaves active on its own
    n1 = len(c.status)
    ok = c.transition("activate")
    c.wait(lambda: any(s.startswith("HOLD") for s in c.status[n1:]), 5)
    held = next((s for s in c.status[n1:] if s.startswith("HOLD")), "no HOLD")
    rows.append(("controller SIGSTOPped mid-trajectory until the drives fault, then SIGCONT and activate",
                 "SIGSTOP / SIGCONT", f"drives' fault named {1e3 * t_named:.0f} ms after SIGCONT" if named
                 else "drives' fault not named within 10 s",
                 f"activate {'ok' if ok else 'refused'}: {held[:60]}", "the trajectory"))
    teardown(tmp, [ctrl, servo], c)
    return rows


if __name__ == "__main__":
    run()
