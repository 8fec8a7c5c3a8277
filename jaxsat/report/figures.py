"""Matplotlib figures of one run of a scenario, like the paper's (SPEC section 6)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxsat.constants import F_C, R_C, V_C  # noqa: E402
from jaxsat.experiment import METRICS  # noqa: E402

__all__ = ["plot_run"]

_AXES = ("x (radial)", "y (along-track)", "z (normal)")
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _style(ax, xlabel, ylabel, title, *, log=False, legend_kw=None):
    """Labels, grid, legend and title shared by the 2-D panels."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(**(legend_kw or {"fontsize": 8}))
    ax.set_title(title)


def _until_done(traj, run=0):
    """Slice a (R, T, ...) trajectory dict to run `run` up to the last running step."""
    running = np.asarray(traj["running"][run]).any(-1)
    T = int(np.nonzero(running)[0].max()) + 1 if running.any() else 1
    T = min(T + 5, running.shape[0])
    return {k: np.asarray(v[run][:T]) for k, v in traj.items()}


def plot_run(result: dict, scenario, path: str | Path, *, title: str, r_c=R_C, v_c=V_C, f_c=F_C):
    """Save a 3x3 panel PNG of run 0 of a ``run_scenario(..., trajectory=True)`` result."""
    tr = _until_done(result["trajectory"])
    t = tr["t"]
    pos = tr["true"][..., :3]
    vel = tr["true"][..., 3:]
    A = pos.shape[1]
    arr = scenario.arrays()
    fig = plt.figure(figsize=(18, 14), constrained_layout=True)
    fig.suptitle(title, fontsize=15)
    gs = fig.add_gridspec(3, 3)

    def agent_label(i):
        return f"agent {i + 1}"

    # 3-D trajectory
    ax = fig.add_subplot(gs[0, 0], projection="3d")
    for i in range(A):
        c = _COLORS[i % len(_COLORS)]
        full = np.vstack([arr["start"][i], pos[:, i]])
        ax.plot(*full.T, color=c, lw=1.2, label=agent_label(i))
        ax.scatter(*arr["waypoints"][i][: arr["n_waypoints"][i]].T, color=c, marker="x", s=50)
    ax.scatter([0], [0], [0], color="k", marker="*", s=120, label="chief")
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_zlabel("z m")
    ax.set_title("trajectory (Hill frame)")
    ax.legend(fontsize=8)

    # planes
    for k, (a, b) in enumerate(((0, 1), (0, 2))):
        ax = fig.add_subplot(gs[0, 1 + k])
        for i in range(A):
            c = _COLORS[i % len(_COLORS)]
            full = np.vstack([arr["start"][i], pos[:, i]])
            ax.plot(full[:, a], full[:, b], color=c, lw=1.2, label=agent_label(i))
            w = arr["waypoints"][i][: arr["n_waypoints"][i]]
            ax.scatter(w[:, a], w[:, b], color=c, marker="x", s=50)
        ax.add_patch(plt.Circle((0, 0), r_c, color="k", alpha=0.15, label=f"r_c = {r_c:g} m"))
        ax.scatter([0], [0], color="k", marker="*", s=100, label="chief")
        ax.set_aspect("equal", adjustable="datalim")
        plane = "x-y plane" if b == 1 else "x-z plane"
        _style(ax, f"{_AXES[a]} m", f"{_AXES[b]} m", f"trajectory, {plane}")

    # distance to current goal
    ax = fig.add_subplot(gs[1, 0])
    d = np.linalg.norm(tr["obs"][..., :3] - tr["waypoint"], axis=-1)
    for i in range(A):
        ax.plot(
            t,
            np.where(tr["running"][:, i], d[:, i], np.nan),
            color=_COLORS[i],
            label=agent_label(i),
        )
    ax.axhline(scenario.acceptance_radius, color="k", ls="--", lw=1, label="acceptance radius")
    _style(ax, "time s", "distance to current waypoint m", "distance to goal", log=True)

    # thrust per axis (agent 1 solid, others dashed)
    ax = fig.add_subplot(gs[1, 1])
    styles = ("-", "--", ":", "-.")
    for i in range(A):
        for k in range(3):
            ax.plot(
                t,
                tr["applied"][:, i, k],
                color=_COLORS[k],
                ls=styles[i % 4],
                lw=0.8,
                label=f"{agent_label(i)} u_{'xyz'[k]}",
            )
    ax.axhline(f_c, color="k", lw=0.8, ls=":")
    ax.axhline(-f_c, color="k", lw=0.8, ls=":")
    ax.set_ylim(-1.3 * f_c, 1.3 * f_c)
    _style(
        ax, "time s", "applied thrust N", "thrust per axis", legend_kw={"fontsize": 7, "ncol": 2}
    )

    # speed
    ax = fig.add_subplot(gs[1, 2])
    sp = np.linalg.norm(vel, axis=-1)
    for i in range(A):
        ax.plot(t, sp[:, i], color=_COLORS[i], label=agent_label(i))
    ax.axhline(v_c, color="r", ls="--", label=f"v_c = {v_c:g} m/s")
    _style(ax, "time s", "speed m/s", "speed")

    # separations
    ax = fig.add_subplot(gs[2, 0])
    for i in range(A):
        ax.plot(
            t,
            np.linalg.norm(pos[:, i], axis=-1),
            color=_COLORS[i],
            label=f"{agent_label(i)} - chief",
        )
    for i in range(A):
        for j in range(i + 1, A):
            ax.plot(
                t,
                np.linalg.norm(pos[:, i] - pos[:, j], axis=-1),
                color="tab:purple",
                label=f"{agent_label(i)} - {agent_label(j)}",
            )
    ax.axhline(r_c, color="r", ls="--", label=f"r_c = {r_c:g} m")
    _style(ax, "time s", "distance m", "separations", log=True)

    # RTA activity
    ax = fig.add_subplot(gs[2, 1])
    for i in range(A):
        ax.plot(
            t,
            tr["intervention"][:, i],
            color=_COLORS[i],
            lw=0.8,
            label=f"{agent_label(i)} |u - u_nom|",
        )
        ax.fill_between(
            t, 0, tr["rta_active"][:, i] * f_c * 2, color=_COLORS[i], alpha=0.12, step="post"
        )
    title = "RTA activity" + ("" if scenario.rta else " (RTA off)")
    _style(ax, "time s", "intervention N (shaded: RTA active)", title)

    # summary text
    ax = fig.add_subplot(gs[2, 2])
    ax.axis("off")
    lines = [f"{k}: {float(np.asarray(result[k])[0]):.2f}" for k in METRICS]
    ax.text(0.02, 0.98, "run 0\n" + "\n".join(lines), va="top", family="monospace", fontsize=12)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
