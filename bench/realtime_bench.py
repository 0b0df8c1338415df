"""5 kHz in real time: the empty deadline loop, the servo and the controller in one process
(bringup, in_process), and in two processes over DDS (topics) - side by side in one run.

Each design runs the full demo (``delta-control demo``: recorder on, x and y lines at 7 m/s,
the 15 g S-curve, pick-and-place), with the demo's SCHED_FIFO priorities and with normal
scheduling (the nodes' shipped defaults).  From each run's summary.json: the servo's real-time
factor (sim time / wall time) against the empty loop measured in the same run, the periods
answered within their period (in process: a controller command for every period the drives are
enabled; two processes: the command answering the previous period's feedback), the 5 kHz
samples recorded, the loop's publish cost per period (in process: encoding and handing over),
the PID rate per wall second and the tracking error of each line.

    .venv/bin/python -m bench.realtime_bench      (part of `make bench`; ~5 min)
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from .common import machine, table

RUNS = [("in process", "in_process", "50,40,30"), ("in process", "in_process", "0,0,0"),
        ("two processes", "topics", "50,40,30"), ("two processes", "topics", "0,0,0")]
SEGMENTS = ("line x, 7 m/s", "line y, 7 m/s", "S-curve 15 g, 8 m/s")


def demo(link: str, prio: str, out: Path, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-m", "delta_control.tools.cli", "demo", "--out", str(out),
                        "--servo-link", link, "--thread-priorities", prio], env=env, capture_output=True, text=True,
                       timeout=900)
    s = out / "summary.json"
    if not s.exists():
        return {"failed": (r.stdout + r.stderr)[-400:]}
    return json.loads(s.read_text())


def _f(x, fmt="{:.2f}"):
    return fmt.format(x) if isinstance(x, (int, float)) else "n/a"


def row(design, prio, s):
    if "failed" in s:
        return [design, prio, "failed: " + s["failed"].replace("\n", " ")[-120:]] + [""] * 8
    sv = s.get("servo", {})
    rms = {g["label"]: g.get("rms_tracking_error_mm") for g in s.get("segments", [])}
    in_proc = s.get("servo_link") == "in_process" or "samples_periods_recorded" in s
    if in_proc:
        rec = (f"{s.get('samples_periods_recorded', 0)} / {s.get('samples_periods_published', 0)} periods, "
               f"{s.get('samples_gaps', '?')} gaps")
        cost = _f(sv.get("loop_publish_us_per_period"), "{:.1f}")
    else:
        rec = f"{s.get('bag_messages_recorded', 0)} / {s.get('bag_messages_published', 0)} messages"
        cost = "(publishes inline)"
    return [design, "SCHED_FIFO 50/40/30" if prio != "0,0,0" else "normal", _f(sv.get("real_time_factor")),
            _f(s.get("servo_rtf_vs_empty_loop")), _f(s.get("fresh_periods_pct"), "{:.1f}"), rec, cost,
            _f(s.get("pid_rate_hz"), "{:.0f}"),
            " / ".join(_f(rms.get(k), "{:.3f}") for k in SEGMENTS)]


def run():
    base = int(os.environ.get("ROS_DOMAIN_ID", "62"))
    rows, empties = [], []
    keep = os.environ.get("DELTA_BENCH_KEEP")          # a directory: each run's out/ is kept there
    with tempfile.TemporaryDirectory() as tmp:
        for k, (design, link, prio) in enumerate(RUNS):
            print(f"[bench] {design}, priorities {prio} ...", file=sys.stderr, flush=True)
            s = demo(link, prio, Path(keep or tmp) / f"run{k}", base + 100 + k)
            rows.append(row(design, prio, s))
            if "empty_loop_real_time_factor" in s:
                empties.append(s["empty_loop_real_time_factor"])
    rows.insert(0, ["empty 5 kHz deadline loop", "(as the run)", " / ".join(f"{x:.2f}" for x in empties),
                    "1.00", "", "", "", "", ""])
    table(f"5 kHz in real time, recorder on ({machine()})",
          ["design", "scheduling", "real-time factor", "of the empty loop", "periods answered, %",
           "5 kHz samples recorded", "loop publish cost, us/period", "PID commands per wall s",
           "RMS mm: line x / line y / S-curve 15 g"], rows)


if __name__ == "__main__":
    run()
