"""Figures of inspection runs: the points coloured by the agent that inspected them, coverage
against time and the separations, from ``run_inspection_batch(..., trajectory=True)``.

``plot_inspection(result, path, title=..., r_c=...)``: run 0 in 3-D (agents' paths, points in
their inspector's colour, uninspected points grey, the chief and its r_c sphere's outline),
coverage vs time (every run, run 0 bold), min agent-agent and agent-chief distance vs time
with the r_c line. ``plot_coverage_compare(bands, path, title=...)``: coverage vs time of
several planners on one plant, each the mean over its runs with the min-max band.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxsat.constants import R_C  # noqa: E402
from jaxsat.report.figures import agent_colors, thin_3d_ticks  # noqa: E402

__all__ = [
    "coverage_band",
    "coverage_curve",
    "figure_coverage_compare",
    "plot_coverage_compare",
    "plot_inspection",
]


def _save(fig, path, dpi) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _active(traj, r):
    """Ticks of run r up to and including the one that finished it."""
    done = np.asarray(traj["done"][r])
    end = int(np.argmax(done)) + 1 if done.any() else done.size
    return slice(0, end)


def coverage_curve(result: dict, r: int = 0):
    """(t (T+1,), coverage fraction (T+1,)) of run r, from t = 0."""
    traj = result["trajectory"]
    s = _active(traj, r)
    P = np.asarray(traj["points"]).shape[1]
    t = np.concatenate([[0.0], np.asarray(traj["t"][r][s])])
    cov = np.concatenate([[0.0], np.asarray(traj["covered"][r][s]) / P])
    return t, cov


def plot_inspection(result: dict, path, *, title: str, r_c: float = R_C, dpi: int = 80) -> Path:
    traj = result["trajectory"]
    R = np.asarray(traj["t"]).shape[0]
    true = np.asarray(traj["true"])  # (R, T, A, 6)
    A = true.shape[2]
    cols = agent_colors(A)
    fig = plt.figure(figsize=(16, 5.2))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    s = _active(traj, 0)
    pts = np.asarray(traj["points"][0])
    owner = np.asarray(result["point_owner"][0])
    for a in range(A):
        p = true[0, s, a, :3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=cols[a], lw=1.0, label=f"agent {a + 1}")
        st = np.asarray(traj["start"][0, a, :3])
        ax.scatter(*st, color=cols[a], marker="o", s=30)
        m = owner == a
        ax.scatter(pts[m, 0], pts[m, 1], pts[m, 2], color=cols[a], marker="*", s=90,
                   edgecolor="k", linewidth=0.4)  # fmt: skip
    m = owner < 0
    if m.any():
        ax.scatter(pts[m, 0], pts[m, 1], pts[m, 2], color="0.6", marker="*", s=90,
                   label="not inspected")  # fmt: skip
    ax.scatter([0], [0], [0], color="k", marker="s", s=30, label="chief")
    u = np.linspace(0, 2 * np.pi, 60)
    ax.plot(r_c * np.cos(u), r_c * np.sin(u), 0 * u, color="r", lw=0.8, label=f"r_c = {r_c:g} m")
    lim = np.abs(np.concatenate([pts, true[0, s, :, :3].reshape(-1, 3)])).max() * 1.05
    ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_zlim(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    thin_3d_ticks(ax, (1, 1, 1))
    ax.set_xlabel("x (radial) m"), ax.set_ylabel("y (along-track) m"), ax.set_zlabel("z m")
    ax.set_title("run 0: points in the colour of their inspector")
    ax.legend(loc="upper left", fontsize=7)

    ax = fig.add_subplot(1, 3, 2)
    for r in list(range(1, R)) + [0]:
        t, cov = coverage_curve(result, r)
        kw = {"lw": 1.8, "color": "k", "label": "run 0"} if r == 0 else {"lw": 0.7, "alpha": 0.4}
        ax.step(t, cov, where="post", **kw)
    ax.set_xlabel("time s"), ax.set_ylabel("coverage (fraction of points)")
    ax.set_ylim(0, 1.02), ax.grid(alpha=0.3), ax.legend(fontsize=8)
    ax.set_title(f"coverage vs time ({R} run(s))")

    ax = fig.add_subplot(1, 3, 3)
    t = np.asarray(traj["t"][0][s])
    pos = true[0, s, :, :3]
    chief = np.linalg.norm(pos, axis=-1).min(-1)
    ax.plot(t, chief, color="k", lw=1.2, label="min agent-chief")
    if A > 1:
        d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        d[:, np.arange(A), np.arange(A)] = np.inf
        ax.plot(t, d.min(axis=(1, 2)), color="tab:purple", lw=1.2, label="min agent-agent")
    ax.axhline(r_c, color="r", ls="--", lw=1.0, label=f"r_c = {r_c:g} m")
    ax.set_xlabel("time s"), ax.set_ylabel("distance m"), ax.grid(alpha=0.3)
    ax.set_ylim(bottom=0), ax.legend(fontsize=8), ax.set_title("separations (run 0)")
    fig.suptitle(title)
    return _save(fig, path, dpi)


def coverage_band(result: dict, n_grid: int = 400):
    """Coverage over every run of a result on one time grid: (t (n_grid,), mean, min, max
    (n_grid,)); each run's coverage is a step function, held at its last value after its end."""
    R = np.asarray(result["trajectory"]["t"]).shape[0]
    curves = [coverage_curve(result, r) for r in range(R)]
    t = np.linspace(0.0, max(float(c[0][-1]) for c in curves), n_grid)
    cov = np.stack([c[1][np.searchsorted(c[0], t, side="right") - 1] for c in curves])
    return t, cov.mean(0), cov.min(0), cov.max(0)


def figure_coverage_compare(bands: dict, *, title: str):
    """bands: label -> ``coverage_band`` -> the mean coverage of each planner over its runs
    with the min-max band (a matplotlib Figure)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label, (t, mean, lo, hi) in bands.items():
        (line,) = ax.plot(t, mean, lw=1.5, label=f"{label}: mean")
        ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, label=f"{label}: min-max")
    ax.set_xlabel("time s"), ax.set_ylabel("coverage (fraction of points)")
    ax.set_ylim(0, 1.02), ax.grid(alpha=0.3), ax.legend(fontsize=8), ax.set_title(title)
    return fig


def plot_coverage_compare(bands: dict, path, *, title: str, dpi: int = 80) -> Path:
    """Save ``figure_coverage_compare``'s figure to path (PNG)."""
    return _save(figure_coverage_compare(bands, title=title), path, dpi)
