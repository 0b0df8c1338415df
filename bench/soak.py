"""``make soak`` (python -m bench.soak [MINUTES]): the whole system in realtime (servo, controller,
bag recorder, the demo's realtime settings) running pick-and-place cycles for MINUTES (default
10); every minute a row: faults, loop rate, missed ticks, feedback age, memory (RSS) and CPU per
process, tracking error.  Growth in memory or drift in the loop figures shows up as a trend."""
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from delta_control.tools.demo import DEFAULT_PACE, DEFAULT_THREAD_PRIORITIES
from delta_control.tools.launch import Proc, config, ros_env, start_node
from delta_control.ros.plumbing.msgs import cartesian_trajectory_msg
from delta_control.control.trajectory import pick_and_place

from .common import table
from .common import Client, _finished, f, proc_cpu


def rss_mb(pid) -> float:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def main(argv) -> int:
    minutes = float(argv[0]) if argv else 10.0
    tmp = Path(tempfile.mkdtemp(prefix="delta_soak_"))
    env = ros_env(int(os.environ.get("ROS_DOMAIN_ID", "64")))
    # the demo's settings = the shipped ones (watchdogs included); only diagnostics more often
    # as make demo: its pace and its thread priorities (DELTA_SOAK_PRIORITIES=0,0,0: normal scheduling)
    prio = [int(x) for x in os.environ.get("DELTA_SOAK_PRIORITIES", ",".join(map(str, DEFAULT_THREAD_PRIORITIES))).split(",")]
    servo = start_node("servo", "servo.node", tmp, env, [config("servo.yaml")],
                       {"diagnostics_rate": 1.0, "autostart": True, "pace_to_commands": int(os.environ.get("DELTA_SOAK_PACE", str(DEFAULT_PACE))),
                        "loop.thread_priority": prio[0]})
    ctrl = start_node("controller", "controller.node", tmp, env, [config("controller.yaml")],
                      {"diagnostics_rate": 1.0, "loop.thread_priority": prio[1]})
    rec = Proc("recorder", [sys.executable, "-m", "delta_control.tools.bag_recorder", "-o", str(tmp / "bag"),
                            "--priority", str(prio[2])], env, tmp)
    procs = [servo, ctrl, rec]
    c = Client(int(env["ROS_DOMAIN_ID"]))
    rows = []
    try:
        c.bring_up()
        cyc = pick_and_place(center=(0.0, 0.0, 0.40), cycles=1)
        t, p, v, a = cyc.sample_uniform(1000)
        from geometry_msgs.msg import PointStamped
        goal = c.node.create_publisher(PointStamped, "/controller/goal", 10)
        c.spin(0.5)
        g = PointStamped()
        g.header.frame_id = "delta_base"
        g.point.x, g.point.y, g.point.z = (float(x) for x in p[0])
        goal.publish(g)
        c.wait(lambda: c.status and c.status[-1].startswith("HOLD: trajectory finished"), 30)
        t_end = time.monotonic() + 60 * minutes
        minute, cycles, faults = 0, 0, 0
        cpu0 = {pr.name: proc_cpu(pr.p.pid) for pr in procs}
        t_min = time.monotonic()
        k0 = len(c.err)
        print(f"[soak] {minutes:g} min of pick-and-place cycles in realtime; a row per minute", flush=True)
        while time.monotonic() < t_end:
            n0 = len(c.status)
            c.traj.publish(cartesian_trajectory_msg(t, p, v, a))
            ok = c.wait(lambda: _finished(c.status[n0:]), 60)
            cycles += 1
            if not ok or any(s.startswith("FAULT") for s in c.status[n0:]):
                faults += 1
                c.spin(0.5)
                print(f"[soak] fault or no completion: {[x for x in c.status[n0:] if 'FAULT' in x or 'rejected' in x][:3]}"
                      f" (last: {c.status[-2:]})", flush=True)
                break
            c.spin(0.05)
            if time.monotonic() - t_min >= 60.0 or time.monotonic() >= t_end:
                minute += 1
                el = time.monotonic() - t_min
                cpu = {pr.name: 100 * (proc_cpu(pr.p.pid) - cpu0[pr.name]) / el for pr in procs}
                e = np.array(c.err[k0:]) * 1e3
                d = c.diag.get("delta_control: controller", {})
                s = c.diag.get("delta_control: servo drives", {})
                rows.append((minute, cycles, faults, f"{f(d, 'pid_rate_hz'):.0f}", f"{f(s, 'fresh_periods_pct'):.0f} %",
                             f"{f(d, 'answer_p99_us'):.0f}", f"{f(s, 'real_time_factor'):.2f}",
                             f"{np.sqrt(np.mean(e ** 2)) if len(e) else math.nan:.3f} / {e.max() if len(e) else math.nan:.3f}",
                             " / ".join(f"{rss_mb(pr.p.pid):.0f}" for pr in procs),
                             " / ".join(f"{cpu[pr.name]:.0f}" for pr in procs)))
                print("[soak] " + " | ".join(str(x) for x in rows[-1]), flush=True)
                cpu0 = {pr.name: proc_cpu(pr.p.pid) for pr in procs}
                t_min, k0 = time.monotonic(), len(c.err)
    finally:
        c.close()
        for pr in procs:
            pr.stop(signal.SIGINT, timeout=30)
        if not os.environ.get("DELTA_SOAK_KEEP"):
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            print(f"[soak] kept {tmp}")
    table(f"Soak: {minutes:g} min realtime, servo + controller + recorder, pick-and-place cycles",
          ["minute", "cycles so far", "faults", "PID rate Hz", "fresh periods", "answer p99 us",
           "servo RTF", "tracking RMS / max mm (this minute)", "RSS MB servo / controller / recorder",
           "CPU % servo / controller / recorder"], rows)
    return 1 if faults else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
