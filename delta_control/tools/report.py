"""``delta-control report BAG [--out DIR]``: plots and a summary of a recorded run.

Writes into DIR (default: BAG_report beside the bag; never over another run's report):
  path_3d.png, path_axes.png   desired vs actual platform path (3-D and per axis)
  tracking_error.png           Cartesian tracking error over time, segments shaded
  joint_error.png              per-joint error q_ref - q in mrad (the tolerances are per joint, rad)
  torques.png                  per-joint command split into PID and feedforward, drive limits
  loop_timing.png              command/feedback period histograms, late ticks
  robot.png                    MuJoCo render of the robot at the peak-speed pose (if offscreen GL works)
  summary.json, summary.md     per-segment error and result (JTC's names), loop statistics, counts
Time axes are the messages' header stamps: the servo's sim time.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


ROBOT_TOPICS = ("controller/state", "controller/status", "delta/servo/drive_state", "delta/servo/samples")


def robot_namespace(topics) -> str:
    """The namespace of the robot a bag holds ('/' at the root, '/robot1/' under /robot1): the
    one in front of the package's topics; ValueError for a bag of several robots."""
    found = {t[: -len(rel)] for t in topics for rel in ROBOT_TOPICS if t.endswith("/" + rel)}
    if len(found) > 1:
        raise ValueError(f"the bag holds several robots ({sorted(found)}): record one per bag")
    return found.pop() if found else "/"


def read_bag(path: Path) -> dict:
    """Every message of the package's topics as arrays (receive time in s from the bag start),
    under their root names (a namespaced robot's /robot1/controller/state as /controller/state;
    its /diagnostics status names without 'robot1/'); joint_states: the actuated joints' messages."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    out: dict = {}
    with AnyReader([path], default_typestore=ts) as r:
        ns = robot_namespace([c.topic for c in r.connections])
        prefix = ns.strip("/") + "/" if ns != "/" else ""

        def root(topic):
            return "/" + topic[len(ns):] if ns != "/" and topic.startswith(ns) else topic
        t0 = r.start_time
        for conn, t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            topic = root(conn.topic)
            if topic == "/joint_states" and len(msg.name) != 3:
                continue                        # every joint of the URDF, for robot_state_publisher
            if topic == "/diagnostics" and prefix:
                for st in msg.status:
                    st.name = st.name[len(prefix):] if st.name.startswith(prefix) else st.name
            out.setdefault(topic, []).append(((t - t0) * 1e-9, msg))
        meta = {"duration_s": (r.end_time - r.start_time) * 1e-9,
                "counts": {root(c.topic): c.msgcount for c in r.connections}, "namespace": ns}
    return {"msgs": out, "meta": meta}


def _stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def extract(bag: dict) -> dict:
    M = bag["msgs"]
    d: dict = {}

    # time axes are the messages' header stamps: the servo's sim time, the clock every node stamps
    # with (receive times in a bag are when the recorder got a message: late, and in bursts)
    def pts(topic, field="point"):
        rows = [(_stamp(m), t, getattr(m, field).x, getattr(m, field).y, getattr(m, field).z) for t, m in M.get(topic, [])]
        return np.array(rows) if rows else np.zeros((0, 5))
    d["platform"] = pts("/controller/platform")
    d["desired"] = pts("/controller/platform_desired")
    d["error"] = pts("/controller/tracking_error", "vector")
    d["true"] = pts("/delta/servo/platform_position")
    ref = M.get("/controller/reference", [])
    d["ref_t"] = np.array([_stamp(m) for _, m in ref])
    # receive time -> sim time, for the topics without a header (effort commands, segment marks)
    js = M.get("/joint_states", [])
    recv, stamp = np.array([t for t, _ in js]), np.array([_stamp(m) for _, m in js])

    def to_sim(t):
        t = np.asarray(t, dtype=float)
        return np.interp(t, recv, stamp) if len(recv) > 1 else t
    d["ff"] = np.array([list(m.effort) for _, m in ref]).reshape(-1, 3)
    cmd = M.get("/delta/servo/effort_command", [])
    d["cmd_recv_t"] = np.array([t for t, _ in cmd])          # when the recorder got them (loop timing)
    d["cmd_t"] = to_sim(d["cmd_recv_t"])
    d["cmd"] = np.array([list(m.data)[:3] for _, m in cmd if len(m.data) >= 3]).reshape(-1, 3)
    fb = M.get("/delta/servo/joint_feedback", [])
    d["fb_t"] = np.array([t for t, _ in fb])
    # the servo in the controller's process: every period in /delta/servo/samples batches (rows of
    # t, position x3, velocity x3, effort x3, command x3, reference x3, feedforward x3; wire.SAMPLE_FIELDS)
    rows, row_t, batch_t, fields = [], [], [], None
    for t, m in M.get("/delta/servo/samples", []):
        n, w = (m.layout.dim[0].size, m.layout.dim[1].size) if len(m.layout.dim) > 1 else (len(m.data) // 13, 13)
        if fields is None:
            fields = m.layout.dim[1].label.split(",") if len(m.layout.dim) > 1 else []
        a = np.asarray(m.data, dtype=float).reshape(n, w)
        if rows and w != rows[0].shape[1]:
            continue                                    # (one layout per bag)
        rows.append(a)
        batch_t.append(t)
        row_t.append(a[:, 0])                           # each period's own sim time
    d["samples"] = np.vstack(rows) if rows else np.zeros((0, 13))
    d["samples_t"] = np.concatenate(row_t) if rows else np.zeros(0)
    d["samples_batch_t"] = np.array(batch_t)
    if len(d["samples"]) and not len(cmd):
        ok = np.isfinite(d["samples"][:, 10:13]).all(axis=1)
        d["cmd_t"], d["cmd"] = d["samples_t"][ok], d["samples"][ok, 10:13]
    # the controller's structured ~/state: (time, state, event, reason); bags from before it existed
    # have ~/status lines only ("STATE: reason")
    # (sim time, state, event, reason, receive time)
    st = [(t, {kv.key: kv.value for kv in m.values}) for t, m in M.get("/controller/state", [])]
    if st:
        d["states"] = [(float(v.get("sim_time_s", to_sim(t))), v["state"], v["event"], v["reason"], t)
                       for t, v in st]
        d["results"] = [(float(v.get("sim_time_s", to_sim(t))), v.get("result", "")) for t, v in st]
    else:
        d["states"] = [(float(to_sim(t)), m.data.split(":")[0], "transition", m.data.split(":", 1)[-1].strip(), t)
                       for t, m in M.get("/controller/status", [])]
        d["results"] = []
    # per joint: measured (/joint_states) against desired (/controller/reference), on their stamps
    d["js_t"] = stamp
    d["q"] = np.array([list(m.position)[:3] for _, m in js]).reshape(-1, 3)
    d["q_ref"] = np.array([list(m.position)[:3] for _, m in ref]).reshape(-1, 3)
    d["segments_marks"] = [(t, m.data) for t, m in M.get("/demo/segment", [])]
    diag = {}
    for t, m in M.get("/diagnostics", []):
        for st in m.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}
    d["diag"] = diag
    if len(d["samples"]) and "reference_1" in (fields or []):
        _from_samples(d, d["samples"], fields)      # every period, over the state topics' decimated views
    return d


def _from_samples(d: dict, a: np.ndarray, fields: list) -> None:
    """Every servo period from /delta/servo/samples (the servo in the controller's process): the
    tracking error of each period the controller answered - FK of the reference it tracked minus
    FK of the encoders (what ~/tracking_error carries at state_publish_rate) - and the joint
    references and feedforward, instead of the state topics' decimated samples."""
    from ..model.robot import DeltaRobot
    col = {f: i for i, f in enumerate(fields)}
    q_all = a[:, [col[f"position_{j}"] for j in (1, 2, 3)]]
    r = a[:, [col[f"reference_{j}"] for j in (1, 2, 3)]]
    ok = np.isfinite(r).all(axis=1)
    t, q, r = a[ok, 0], q_all[ok], r[ok]
    robot = DeltaRobot()
    p = robot.forward_kinematics(q, strict=False) if len(q) else np.zeros((0, 3))
    pd = robot.forward_kinematics(r, strict=False) if len(r) else np.zeros((0, 3))
    tt = np.column_stack([t, t])
    d["platform"], d["desired"], d["error"] = np.hstack([tt, p]), np.hstack([tt, pd]), np.hstack([tt, pd - p])
    d["js_t"], d["q"] = a[:, 0], q_all
    d["ref_t"], d["q_ref"] = t, r
    if "feedforward_1" in col:
        d["ff"] = a[ok][:, [col[f"feedforward_{j}"] for j in (1, 2, 3)]]


def segments(d) -> list[dict]:
    """Windows of TRACKING: from the transition into TRACKING to the next one into HOLD or
    FAULT.  The label is the latest /demo/segment mark before it (else the reason)."""
    segs, cur = [], None
    marks = d["segments_marks"]
    for t, state, event, reason, t_recv in d["states"]:
        if event != "transition":
            continue
        if state == "TRACKING" and cur is None:
            label = [m for tm, m in marks if tm <= t_recv]    # marks and states: both sent at once
            cur = {"label": label[-1] if label else reason[:60], "t0": t}
        elif cur is not None and state in ("HOLD", "FAULT"):
            cur["t1"] = t
            cur["ended"] = state
            segs.append(cur)
            cur = None
    # each one's result (JTC's names): the first the controller reports after it ended
    starts = [s["t0"] for s in segs[1:]] + [math.inf]
    for s, t_next in zip(segs, starts):
        s["result"] = next((r for t, r in d.get("results", []) if s["t1"] <= t < t_next and r), "")
    return segs


def error_stats(d, t0=-math.inf, t1=math.inf) -> dict:
    e = d["error"]
    m = (e[:, 0] >= t0) & (e[:, 0] <= t1)
    if not m.any():
        return {"rms_tracking_error_mm": float("nan"), "max_tracking_error_mm": float("nan"), "samples": 0}
    n = np.linalg.norm(e[m, 2:5], axis=1) * 1e3
    return {"rms_tracking_error_mm": float(np.sqrt(np.mean(n ** 2))), "max_tracking_error_mm": float(n.max()),
            "samples": int(m.sum())}


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def summarize(d, meta, extra: dict | None = None) -> dict:
    segs = segments(d)
    out = {"segments": []}
    for s in segs:
        st = error_stats(d, s["t0"], s["t1"])
        out["segments"].append({"label": s["label"], "duration_s": s["t1"] - s["t0"], "ended": s["ended"],
                                "result": s.get("result", ""), **st})
    # overall = the target segments; approach moves (slow, near-zero error) would dilute it
    main_segs = [s for s in segs if not s["label"].startswith("approach")] or segs
    tracked = [s for s in out["segments"] if s["samples"]]
    if tracked:
        e = d["error"]
        m = np.zeros(len(e), bool)
        for s in main_segs:
            m |= (e[:, 0] >= s["t0"]) & (e[:, 0] <= s["t1"])
        n = np.linalg.norm(e[m, 2:5], axis=1) * 1e3
        out["rms_tracking_error_mm"] = float(np.sqrt(np.mean(n ** 2)))
        out["max_tracking_error_mm"] = float(n.max())
    else:
        out["rms_tracking_error_mm"] = out["max_tracking_error_mm"] = float("nan")
    c = {k: _num(v) for k, v in d["diag"].get("delta_control: controller", {}).items()}
    s = {k: _num(v) for k, v in d["diag"].get("delta_control: servo drives", {}).items()}
    out["pid_rate_hz"] = c.get("pid_rate_hz", float("nan"))
    out["ff_rate_hz"] = c.get("ff_rate_hz", float("nan"))
    # every PID tick answers a period of the servo's 5 kHz deadline loop: its timing is the clock's
    out["pid_ticks_within_50us_pct"] = s.get("loop_within_50us_pct", float("nan"))
    for k in ("fresh_periods_pct", "command_lag_p50_periods", "command_lag_p99_periods",
              "waited_for_controller_periods"):
        out[k] = s.get(k, float("nan"))
    for k in ("answer_p50_us", "answer_p99_us"):
        out[k] = c.get(k, float("nan"))
    out["controller"] = c
    out["servo"] = s
    out["bag"] = meta
    if len(d["cmd_recv_t"]) > 2:
        dt = np.diff(d["cmd_recv_t"]) * 1e6
        out["command_period_us"] = {"p50": float(np.percentile(dt, 50)), "p99": float(np.percentile(dt, 99)),
                                    "max": float(dt.max()), "over_250us": int(np.count_nonzero(dt > 250))}
    if extra:
        out.update(extra)
    return out


def markdown(s: dict) -> str:
    L = ["| segment | duration s | RMS error mm | max error mm | ended | result |", "|---|---|---|---|---|---|"]
    results = s.get("trajectory_results", {})
    for g in s["segments"]:
        L.append(f"| {g['label']} | {g['duration_s']:.3f} | {g['rms_tracking_error_mm']:.3f} | "
                 f"{g['max_tracking_error_mm']:.3f} | {g['ended']} | {g.get('result') or results.get(g['label'], '')} |")
    L.append(f"| **all target segments** (approach moves excluded) | | **{s['rms_tracking_error_mm']:.3f}** | "
             f"**{s['max_tracking_error_mm']:.3f}** | | |")
    L += ["", "| loop statistic | value |", "|---|---|"]
    keys = [("pid_rate_hz", "PID rate (commands per wall second), Hz"),
            ("ff_rate_hz", "feedforward rate (updates per wall second of TRACKING), Hz"),
            ("pid_ticks_within_50us_pct", "5 kHz clock (servo loop) ticks within 50 us of deadline, %"),
            ("fresh_periods_pct", "servo periods whose command answers the previous feedback, %"),
            ("command_lag_p50_periods", "command lag p50, periods"), ("command_lag_p99_periods", "command lag p99, periods"),
            ("answer_p50_us", "controller answer latency p50, us"), ("answer_p99_us", "controller answer latency p99, us"),
            ("waited_for_controller_periods", "periods the sim waited for the controller (pacing)")]
    sv0 = s.get("servo", {})
    why_na = ("n/a (in process: the update runs inside the servo's period)" if sv0.get("in_process") in (True, "True")
              else "n/a (lockstep: the servo steps once per command)")
    for k, name in keys:
        v = s.get(k)
        if isinstance(v, float) and math.isnan(v):
            v = why_na
        L.append(f"| {name} | {v:.1f} |" if isinstance(v, float) else f"| {name} | {v} |")
    c = s.get("controller", {})
    for k in ("core_tick_p50_us", "core_tick_p99_us", "ff_tick_p99_us"):
        if k in c:
            L.append(f"| {k} | {c[k]:.4g} |" if isinstance(c[k], float) else f"| {k} | {c[k]} |")
    sv = s.get("servo", {})
    for k in ("real_time_factor", "loop_cycles", "commands_accepted", "dropped_periods", "closure_error_mm",
              "commands_rejected", "foreign_commands_rejected"):
        if k in sv:
            L.append(f"| servo {k} | {sv[k]:.4g} |" if isinstance(sv[k], float) else f"| servo {k} | {sv[k]} |")
    for k in ("bag_messages_published", "bag_messages_recorded"):
        if k in s:
            L.append(f"| {k} | {s[k]} |")
    return "\n".join(L)


def plot_all(d, segs, out: Path, limit: float) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    made = []
    P, D = d["platform"], d["desired"]
    if len(P) and len(D):
        fig = plt.figure(figsize=(6.5, 5.5))
        ax = fig.add_subplot(projection="3d")
        ax.plot(D[:, 2], D[:, 3], D[:, 4], "k-", lw=1.0, label="desired")
        ax.plot(P[:, 2], P[:, 3], P[:, 4], "r--", lw=0.8, label="actual (FK of encoders)")
        ax.invert_zaxis()
        ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m] (down)")
        ax.legend(); ax.set_title("platform path")
        fig.tight_layout(); fig.savefig(out / "path_3d.png", dpi=100); plt.close(fig)
        made.append("path_3d.png")
        fig, axs = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
        E = d["error"]
        for k, name in enumerate("xyz"):
            axs[k].plot(D[:, 0], D[:, 2 + k], "k-", lw=1.0, label="desired")
            axs[k].plot(P[:, 0], P[:, 2 + k], "r--", lw=0.8, label="actual")
            axs[k].set_ylabel(f"{name} [m]"); axs[k].grid(alpha=0.3)
            if len(E):      # the error is sub-millimetre: on its own axis, or it hides under the path
                ex = axs[k].twinx()
                ex.plot(E[:, 0], E[:, 2 + k] * 1e3, color="tab:blue", lw=0.5, alpha=0.7, label="desired - actual")
                ex.set_ylabel(f"{name} error [mm]", color="tab:blue")
                ex.tick_params(axis="y", colors="tab:blue")
                if k == 0:
                    ex.legend(loc="lower right", fontsize=8)
        axs[0].legend(loc="upper right"); axs[-1].set_xlabel("sim time [s] (header stamps)")
        fig.tight_layout(); fig.savefig(out / "path_axes.png", dpi=100); plt.close(fig)
        made.append("path_axes.png")
    E = d["error"]
    if len(E):
        fig, ax = plt.subplots(figsize=(10, 4.2))
        ax.plot(E[:, 0], np.linalg.norm(E[:, 2:5], axis=1) * 1e3, lw=0.7)
        names = []
        for i, s in enumerate(segs, 1):          # numbered spans, the names in a caption: no overlap
            approach = s["label"].startswith("approach")
            ax.axvspan(s["t0"], s["t1"], color="tab:gray" if approach else "tab:green", alpha=0.12 if approach else 0.2)
            ax.text(0.5 * (s["t0"] + s["t1"]), 0.97, str(i), transform=ax.get_xaxis_transform(), ha="center",
                    va="top", fontsize=8)
            st = error_stats(d, s["t0"], s["t1"])
            names.append(f"{i} {s['label']}: {st['rms_tracking_error_mm']:.3f} / {st['max_tracking_error_mm']:.3f}")
        ax.set_xlabel("sim time [s] (header stamps)"); ax.set_ylabel("|p_desired - p| [mm]"); ax.grid(alpha=0.3)
        ax.set_title("Cartesian tracking error (green: target segments, grey: approach moves)")
        lines, cur = [], "segment: RMS / max error mm"
        for n in names:                      # wrapped between entries, never inside one
            if len(cur) + 3 + len(n) > 140:
                lines.append(cur)
                cur = n
            else:
                cur = f"{cur}   {n}"
        caption = "\n".join(lines + [cur])
        fig.text(0.01, 0.01, caption, fontsize=7, va="bottom")
        fig.tight_layout(rect=(0, 0.04 + 0.03 * caption.count("\n"), 1, 1))
        fig.savefig(out / "tracking_error.png", dpi=100); plt.close(fig)
        made.append("tracking_error.png")
    if len(d["q"]) > 1 and len(d["q_ref"]) > 1:
        fig, axs = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
        inside = (d["js_t"] >= d["ref_t"][0]) & (d["js_t"] <= d["ref_t"][-1])   # where a reference was sent
        t, q = d["js_t"][inside], d["q"][inside]
        tol = 1e3 * 0.02                                         # constraints.<joint>.trajectory's default
        for j in range(3):
            e = 1e3 * (np.interp(t, d["ref_t"], d["q_ref"][:, j]) - q[:, j])
            axs[j].plot(t, e, lw=0.7)
            for s_ in segs:
                axs[j].axvspan(s_["t0"], s_["t1"], color="tab:green", alpha=0.12)
            axs[j].set_ylabel(f"joint {j + 1} [mrad]"); axs[j].grid(alpha=0.3)
        axs[-1].set_xlabel("sim time [s] (header stamps)")
        axs[0].set_title(f"joint error q_ref - q per joint (green: trajectories; path tolerance default ±{tol:g} mrad)")
        fig.tight_layout(); fig.savefig(out / "joint_error.png", dpi=100); plt.close(fig)
        made.append("joint_error.png")
    if len(d["cmd"]) and len(d["ff"]):
        fig, axs = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
        for j in range(3):
            ff = np.interp(d["cmd_t"], d["ref_t"], d["ff"][:, j])
            axs[j].plot(d["cmd_t"], d["cmd"][:, j], lw=0.8, label="command (total)")
            axs[j].plot(d["cmd_t"], ff, lw=0.8, label="feedforward")
            axs[j].plot(d["cmd_t"], d["cmd"][:, j] - ff, lw=0.8, label="PID part")
            for s_ in (1, -1):
                axs[j].axhline(s_ * limit, color="r", ls=":", lw=1)
            axs[j].set_ylabel(f"joint {j + 1} [N m]"); axs[j].grid(alpha=0.3)
        axs[0].legend(loc="upper right", fontsize=8); axs[-1].set_xlabel("sim time [s] (header stamps)")
        axs[0].set_title(f"joint torques (drive limit +-{limit:g} N m dotted)")
        fig.tight_layout(); fig.savefig(out / "torques.png", dpi=100); plt.close(fig)
        made.append("torques.png")
    S = d["samples"]
    if len(S) > 2:            # the servo in the controller's process: every period is a row
        fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
        step = np.diff(S[:, 0]) * 1e6
        gaps = int(np.count_nonzero(step > 300))
        axs[0].hist(np.clip(step, 0, 1000), bins=np.arange(-5.0, 1010.0, 10.0), log=True)   # 200 us mid-bin
        axs[0].set_title(f"/delta/servo/samples: sim time between recorded periods\n{len(S)} periods, {gaps} gaps",
                         fontsize=10)
        axs[0].set_xlabel("sim time step between successive rows [us] (clipped at 1000)")
        axs[0].set_ylabel("periods (log scale)")
        bt = d["samples_batch_t"]
        if len(bt) > 2:
            dt = np.diff(bt) * 1e6
            axs[1].hist(np.clip(dt, 0, 20000), bins=np.linspace(0, 20000, 101), log=True)
            axs[1].set_title(f"samples messages: publish period (bag log time)\np50 {np.percentile(dt, 50):.0f} us, "
                             f"{np.count_nonzero(dt > 5000)} of {len(dt)} > 5 ms", fontsize=10)
            axs[1].set_xlabel("period between successive messages [us] (clipped at 20 ms)")
            axs[1].set_ylabel("messages (log scale)")
        fig.tight_layout(); fig.savefig(out / "loop_timing.png", dpi=100); plt.close(fig)
        made.append("loop_timing.png")
    elif len(d["cmd_recv_t"]) > 2:
        fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
        for ax, (t, name) in zip(axs, ((d["cmd_recv_t"], "effort command"), (d["fb_t"], "joint feedback"))):
            if len(t) < 3:
                continue
            dt = np.diff(t) * 1e6
            late = np.count_nonzero(dt > 250)
            ax.hist(np.clip(dt, 0, 1000), bins=100, log=True)
            ax.set_title(f"{name}: publish period (bag log time = send time)\np50 {np.percentile(dt, 50):.0f} us, {late} of {len(dt)} > 250 us",
                         fontsize=10)
            ax.set_xlabel("period between successive messages [us] (clipped at 1000)")
            ax.set_ylabel("messages (log scale)")
        fig.tight_layout(); fig.savefig(out / "loop_timing.png", dpi=100); plt.close(fig)
        made.append("loop_timing.png")
    return made


def render_robot(d, out: Path, params) -> str:
    """A MuJoCo picture of the robot at the fastest point of the run (needs offscreen GL)."""
    import os
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from ..sim.mjcf import MjDelta
    from ..model.robot import DeltaRobot
    P = d["desired"]
    if len(P) < 3:
        return "no path"
    v = np.linalg.norm(np.diff(P[:, 2:5], axis=0), axis=1)
    p = P[int(np.argmax(v)), 2:5]
    sim = MjDelta(params, "full")
    theta = DeltaRobot(params).inverse_kinematics(p)
    sim.set_configuration(theta, p)
    mujoco.mj_forward(sim.model, sim.data)
    with mujoco.Renderer(sim.model, 480, 640) as r:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [0, 0, 0.25]; cam.distance = 1.3; cam.azimuth = 60; cam.elevation = 20
        r.update_scene(sim.data, cam)
        img = r.render()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 5.3))
    ax.imshow(img[::-1])                           # world z points down: flip to hang the robot
    ax.set_axis_off()
    ax.set_title("the MuJoCo model (full variant) at the fastest point of the desired path", fontsize=9)
    fig.text(0.02, 0.02, f"platform p = {np.round(p, 4).tolist()} m,  arm angles theta = {np.round(theta, 3).tolist()} rad\n"
             "orange: arms (actuated), grey: rod pairs, top: the fixed base; view 60 deg azimuth, 20 deg elevation",
             fontsize=7.5, color="0.2")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(out / "robot.png", dpi=100)
    plt.close(fig)
    return "robot.png"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="delta-control report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--out", default=None, help="where the plots and summaries go (default: BAG_report beside the bag)")
    ap.add_argument("--extra", default=None, help="JSON file whose keys are merged into the summary")
    args = ap.parse_args(argv)
    from ..model.params import DeltaParams
    bag_path = Path(args.bag)
    # beside the bag, never over another run's report (out/run1 -> out/run1_report)
    out = Path(args.out) if args.out else bag_path.parent / f"{bag_path.name.rstrip('/')}_report"
    out.mkdir(parents=True, exist_ok=True)
    print(f"[report] reading {bag_path} ...", flush=True)
    try:
        bag = read_bag(bag_path)
    except Exception as e:
        print(f"[report] cannot read {bag_path}: {e}", file=sys.stderr)
        return 2
    d = extract(bag)
    extra = json.loads(Path(args.extra).read_text()) if args.extra else None
    s = summarize(d, bag["meta"], extra)
    P = DeltaParams.default()
    made = plot_all(d, segments(d), out, P.drive_torque_limit)
    try:
        made.append(render_robot(d, out, P))
    except Exception as e:          # no EGL/OSMesa on this machine: say so, keep the rest
        s["robot_render"] = f"skipped: {type(e).__name__}: {str(e)[:120]}"
    s["plots"] = made
    (out / "summary.json").write_text(json.dumps(s, indent=2, default=str))
    (out / "summary.md").write_text(markdown(s) + "\n")
    print(markdown(s))
    print(f"[report] wrote {', '.join(made)}, summary.json, summary.md to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
