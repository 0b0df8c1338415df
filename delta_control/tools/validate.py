"""Reproduce the paper's Fig. 5: joint torques of the simplified model (Eqs 20-21) against a
MuJoCo "full" model whose link-2 rods carry distributed mass (the role ADAMS played).

``delta-control validate --out out`` writes ``fig5_torques.png``, ``fig5_table.md`` and
``fig5.json``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..model import dynamics as dyn
from ..model import kinematics as kin
from ..sim.mjcf import MjDelta
from ..model.params import DeltaParams
from ..control.trajectory import Trajectory, paper_line


def mujoco_torques(sim: MjDelta, traj: Trajectory, t: np.ndarray, h: float = 5e-5):
    """Constrained inverse dynamics in MuJoCo along a trajectory.

    Arms and platform states come from the analytic kinematics (verified separately against
    finite differences); the rods' U-joint rates of the full variant come from central
    differences of their exact angles (sample times must keep h away from the law's switches).
    Returns (tau (N, 3), max least-squares residual).
    """
    P = sim.params
    p, v, a = traj.sample(t)
    tdd, td, legs = kin.joint_accelerations(P, p, v, a)
    th = legs.theta1
    m = sim.model
    tau = np.zeros((len(t), 3))
    worst = 0.0
    if sim.variant == "full":
        pp, _, _ = traj.sample(t + h)
        pm, _, _ = traj.sample(t - h)
        thp = kin.inverse_kinematics_legs(P, pp).theta1
        thm = kin.inverse_kinematics_legs(P, pm).theta1
    for k in range(len(t)):
        q = np.zeros(m.nq); qd = np.zeros(m.nv); qdd = np.zeros(m.nv)
        q[sim.arm_q], qd[sim.arm_v], qdd[sim.arm_v] = th[k], td[k], tdd[k]
        q[sim.plat_q], qd[sim.plat_v], qdd[sim.plat_v] = p[k], v[k], a[k]
        if sim.variant == "full":
            r0 = sim.rod_angles(th[k], p[k]).ravel()
            rp = sim.rod_angles(thp[k], pp[k]).ravel()
            rm = sim.rod_angles(thm[k], pm[k]).ravel()
            q[sim.rod_q.ravel()] = r0
            qd[sim.rod_v.ravel()] = (rp - rm) / (2 * h)
            qdd[sim.rod_v.ravel()] = (rp - 2 * r0 + rm) / h ** 2
        tau[k], _, res = sim.inverse_torques(q, qd, qdd)
        worst = max(worst, res)
    return tau, worst


def fig5(params: DeltaParams | None = None, rate_hz: float = 2000.0):
    """Torques along the paper's x and y lines: {axis: dict(t, model, full)} and a stats table."""
    P = params or DeltaParams.default()
    full = MjDelta(P, "full")
    out, rows = {}, []
    for axis in ("x", "y"):
        traj = paper_line(axis, center=P.home)
        # half-period offset keeps the finite-difference stencil off the law's switching instants
        t = (np.arange(int(traj.duration * rate_hz)) + 0.5) / rate_hz
        p, v, a = traj.sample(t)
        model = dyn.inverse_dynamics(P, p, v, a).tau
        tf, _ = mujoco_torques(full, traj, t)
        out[axis] = {"t": t, "model": model, "full": tf}
        for j in range(3):
            diff = model[:, j] - tf[:, j]
            peak = np.abs(tf[:, j]).max()
            rows.append({"line": axis, "joint": j + 1, "peak_full_Nm": float(peak),
                         "peak_model_Nm": float(np.abs(model[:, j]).max()),
                         "max_diff_Nm": float(np.abs(diff).max()), "rms_diff_Nm": float(np.sqrt(np.mean(diff ** 2))),
                         "max_diff_pct": float(100 * np.abs(diff).max() / peak),
                         "rms_diff_pct": float(100 * np.sqrt(np.mean(diff ** 2)) / peak)})
    return out, rows


def table_markdown(rows) -> str:
    lines = ["| line | joint | peak (full) N m | peak (model) N m | max diff N m | RMS diff N m | max diff % peak | RMS diff % peak |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['line']} | {r['joint']} | {r['peak_full_Nm']:.3f} | {r['peak_model_Nm']:.3f} | "
                     f"{r['max_diff_Nm']:.4f} | {r['rms_diff_Nm']:.4f} | {r['max_diff_pct']:.2f} | {r['rms_diff_pct']:.2f} |")
    return "\n".join(lines)


def plot(out, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    colors = ["tab:blue", "tab:orange", "tab:green"]
    for ax, axis in zip(axes, ("x", "y")):
        d = out[axis]
        for j in range(3):
            ax.plot(d["t"] * 1e3, d["model"][:, j], "-", color=colors[j], lw=1.6, label=f"joint {j + 1} model (Eq 21)")
            ax.plot(d["t"] * 1e3, d["full"][:, j], ":", color=colors[j], lw=2.4,
                    label=f"joint {j + 1} MuJoCo full")
        ax.set_title(f"line along {axis}: 0.525 m, 7 m/s, 100 m/s$^2$, payload 0.5 kg")
        ax.set_xlabel("time [ms]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("joint torque [N m]")
    axes[1].legend(fontsize=7, ncol=2, loc="lower right")
    fig.suptitle("Fig. 5 reproduced - solid: simplified dynamics, dotted: MuJoCo with distributed rod mass")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(out_dir: str = "out", params_file: str | None = None) -> int:
    P = DeltaParams.from_yaml(params_file) if params_file else DeltaParams.default()
    outdir = Path(out_dir)
    outdir.mkdir(parents=True, exist_ok=True)
    print("[validate] inverse dynamics along the paper's x and y lines: model vs MuJoCo full ...", flush=True)
    out, rows = fig5(P)
    plot(out, outdir / "fig5_torques.png")
    md = table_markdown(rows)
    (outdir / "fig5_table.md").write_text(md + "\n")
    (outdir / "fig5.json").write_text(json.dumps(rows, indent=2))
    print(md)
    print(f"[validate] wrote {outdir / 'fig5_torques.png'}, {outdir / 'fig5_table.md'}, {outdir / 'fig5.json'}")
    return 0
