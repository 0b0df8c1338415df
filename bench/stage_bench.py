"""Where each microsecond of a 5 kHz period goes: the composed loop (bringup, the servo and the
controller in one process) running the full demo with the recorder on, its stages timed
(ros/servo/stage_times.py, DELTA_STAGE_TIMES), p50 / p99 / mean per period, beside the loop's
own figures from the same run (ticks per wall second, RTF against the empty loop).  Compiled
(numba: steady runs - the deadline loop and its steady periods in one call -, the model and the PID elsewhere) and the Python path, side
by side in one run (DELTA_CONTROL_JIT=0); each stage over the periods it ran in.

    .venv/bin/python -m bench.stage_bench      (part of `make bench`; ~2 min)
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from .common import machine, table

STAGES = [("period", "the whole period, either kind (read -> update -> write -> step -> record)"),
          ("period on the CPU", "  the loop thread on the CPU in a Python-path period (a steady run's ticks have no CPU clock)"),
          ("steady period", "a tick of a steady run (the compiled deadline loop, no Python: steady_kernel.steady_run)"),
          ("controller update", "a Python-path period: controller update (its queued operations and tick)"),
          ("supervision", "  of which supervision"), ("feedforward", "  of which the model term (feedforward)"),
          ("drives", "drive model (watchdog, current loop, encoder, command)"),
          ("physics", "physics: MuJoCo's 2 substeps and their Python"),
          ("mj_step", "  of which the call into MuJoCo (mj_step, 2 substeps)"),
          ("recording", "recording (the sample batch, the 1 kHz topics)"),
          ("outbox hand-off", "  of which the hand-off to the outbox")]


def demo(out: Path, domain: int, jit: bool) -> tuple[dict, dict]:
    times = out / "stage_times.json"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               DELTA_STAGE_TIMES=str(times), DELTA_CONTROL_JIT="1" if jit else "0")
    subprocess.run([sys.executable, "-m", "delta_control.tools.cli", "demo", "--out", str(out), "--cycles", "1"],
                   env=env, capture_output=True, text=True, timeout=900)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return (json.loads(times.read_text()) if times.exists() else {}), summary


def _f(x, fmt="{:.1f}"):
    return fmt.format(x) if isinstance(x, (int, float)) else "n/a"


def run():
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, jit in enumerate((True, False)):
            runs.append(demo(Path(tmp) / f"run{k}", 185 + k, jit))
    rows = []
    for key, label in STAGES:
        row = [label]
        for st, _s in runs:
            d = st.get(key, {})
            row += [_f(d.get("p50_us")), _f(d.get("p99_us")), _f(d.get("mean_us"))]
        rows.append(row)
    for label, get in (("servo ticks per wall second (5000 = every period on its own deadline)",
                        lambda s: _f(s.get("servo", {}).get("ticks_per_wall_s"), "{:.0f}")),
                       ("real-time factor / the empty loop's in the same run",
                        lambda s: f"{_f(s.get('servo', {}).get('real_time_factor'), '{:.2f}')} / "
                                  f"{_f(s.get('empty_loop_real_time_factor'), '{:.2f}')}"),
                       ("periods answered in their period, %", lambda s: _f(s.get("fresh_periods_pct"))),
                       ("periods run in compiled runs (the controller's steady ones + the idle ones before it), %", lambda s: _f(
                           100.0 * (s.get("servo", {}).get("steady_periods", 0) + s.get("servo", {}).get("steady_idle_periods", 0))
                           / max(1, s.get("servo", {}).get("samples_recorded_periods", 1)))),
                       ("loop work per tick p50 / p99, us", lambda s: f"{_f(s.get('servo', {}).get('loop_work_p50_us'))} / "
                                                                   f"{_f(s.get('servo', {}).get('loop_work_p99_us'), '{:.0f}')}"),
                       ("line x / y RMS error, mm", lambda s: " / ".join(
                           _f(g.get("rms_tracking_error_mm"), "{:.3f}") for g in s.get("segments", [])
                           if g.get("label") in ("line x, 7 m/s", "line y, 7 m/s")))):
        rows.append([label] + sum(([get(s), "", ""] for _st, s in runs), []))
    table(f"One composed 5 kHz period, us per period, demo with the recorder on ({machine()})",
          ["stage (over the periods it ran in)", "compiled (steady periods, model, PID): p50", "p99", "mean",
           "Python path (DELTA_CONTROL_JIT=0): p50", "p99", "mean"], rows)


if __name__ == "__main__":
    run()
