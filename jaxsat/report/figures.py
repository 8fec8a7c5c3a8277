"""Matplotlib figures of a scenario's Monte Carlo runs, like the paper's (SPEC section 6).

``plot_run(result, scenario, path, title=...)`` draws every run of a
``run_scenario(..., trajectory=True)`` result: runs 1.. faint, run 0 bold. Panels: 3-D
trajectory (equal aspect), x-y and x-z projections (the r_c disc there is only the sphere's
cross-section: the separations panel is the authority on r_c), distance to the current
waypoint, thrust per axis, speed (each tick's between-tick peak, the envelope the table's max_speed
reports) with the v_c line, separations (agent-chief and every
agent-agent pair in its own colour) with the r_c line, RTA activity (or, with the RTA off,
cumulative delta-v) and a summary of run 0. Starts are marked with circles, waypoints with
crosses; legends sit outside the data.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from jaxsat.constants import F_C, R_C, V_C  # noqa: E402
from jaxsat.experiment import METRICS  # noqa: E402

__all__ = ["plot_run", "figure_run", "FigureQueue", "agent_colors", "pair_colors"]

_AXES = ("x (radial)", "y (along-track)", "z (normal)")
_FAINT = {"lw": 0.6, "alpha": 0.3}
_BOLD = {"lw": 1.6, "alpha": 1.0}


def agent_colors(n: int) -> list:
    """n distinct agent colours (tab10, then tab20)."""
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def pair_colors(n_pairs: int) -> list:
    """Distinct colours for agent-agent pairs, unlike the agents' (Dark2, then Set1)."""
    names = ("Dark2", "Set1", "Set2")
    out = []
    for nm in names:
        cm = plt.get_cmap(nm)
        out += [cm(i) for i in range(cm.N)]
    return [out[i % len(out)] for i in range(n_pairs)]


def _legend_outside(ax, **kw):
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize=kw.pop("fontsize", 8),
            **kw,
        )


#: tick labels along the longest axis of a 3-D panel (others get fewer, by their length)
TICKS_3D = 5


def thin_3d_ticks(ax, box) -> None:
    """Tick counts of a 3-D panel proportional to its box's axis lengths `box` (3,) (as set
    by ``set_box_aspect``): a short axis of an equal-aspect box gets 2-3 labels, not a pile."""
    box = np.asarray(box, np.float64)
    for axis, length in zip((ax.xaxis, ax.yaxis, ax.zaxis), box / box.max(), strict=True):
        axis.set_major_locator(MaxNLocator(nbins=max(1, round(TICKS_3D * length))))


def _style(ax, xlabel, ylabel, title, *, log=False):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    _legend_outside(ax)


def _until_done(traj, run=0):
    """Slice a (R, T, ...) trajectory dict to run `run` up to its last running step (+5)."""
    running = np.asarray(traj["running"][run]).any(-1)
    T = int(np.nonzero(running)[0].max()) + 1 if running.any() else 1
    T = min(T + 5, running.shape[0])
    return {k: np.asarray(v[run][:T]) for k, v in traj.items()}


def _runs_order(R):
    """Draw faint runs first and run 0 last (on top)."""
    return [*range(1, R), 0]


def _rta_limits(scenario, rta, r_c, v_c, f_c):
    params = getattr(rta, "params", None)
    if params is None and hasattr(scenario, "rta_params"):
        try:
            params = scenario.rta_params()
        except Exception:
            params = None
    if params is not None:
        r_c = params.r_c if r_c is None else r_c
        v_c = params.v_c if v_c is None else v_c
        f_c = params.f_c if f_c is None else f_c
    return (R_C if r_c is None else r_c, V_C if v_c is None else v_c, F_C if f_c is None else f_c)


def plot_run(result: dict, scenario, path: str | Path, *, title: str, dpi: int = 80, **kw):
    """Save a 3x3 panel PNG of every run of a ``run_scenario(..., trajectory=True)`` result
    (``figure_run``'s figure; keywords r_c, v_c, f_c, rta go to it). Returns the path."""
    fig = figure_run(result, scenario, title=title, **kw)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


class FigureQueue:
    """``plot_run`` on one background thread, in submission order: the caller computes the
    next Monte Carlo batch (XLA runs without the GIL) while the last batch's figure is drawn.
    pyplot is only used from that thread. A context manager: leaving it waits until every
    figure is written and raises the first drawing error (after an error in the block, the
    figures not yet started are dropped).

        with FigureQueue() as figures:
            figures.submit(result, scenario, path, title=...)   # plot_run's arguments
    """

    def __init__(self):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxsat-figures")
        self._futures = []

    def submit(self, *args, **kw) -> None:
        self._futures.append(self._pool.submit(plot_run, *args, **kw))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)
        if exc_type is None:
            for f in self._futures:
                f.result()
        return False


def figure_run(
    result: dict,
    scenario,
    *,
    title: str,
    r_c=None,
    v_c=None,
    f_c=None,
    rta=None,
    table: dict | None = None,
    rta_label: str | None = None,
):
    """The 3x3 panel matplotlib Figure of every run (module docstring).

    r_c, v_c, f_c default to the RTA filter's (``rta.params``), else the scenario's RTA
    parameters, else jaxsat.constants' R_C, V_C, F_C (50 m, 3 m/s, 1 N). table: the result
    of every run of the table (``run_scenario``) when only some of them are drawn: the title
    says how many of how many, and the summary box gives the table's min and max over all of
    them. rta_label: the RTA preset's name, shown in the title."""
    r_c, v_c, f_c = _rta_limits(scenario, rta, r_c, v_c, f_c)
    ref = "" if scenario.rta else " (RTA off: reference)"
    traj = result["trajectory"]
    R = int(np.asarray(traj["t"]).shape[0])
    table = result if table is None else table
    N = int(np.asarray(table[METRICS[0]]).size)
    runs = [_until_done(traj, r) for r in range(R)]
    A = runs[0]["true"].shape[1]
    arr = scenario.arrays()
    colors = agent_colors(A)
    pairs = [(i, j) for i in range(A) for j in range(i + 1, A)]
    pcolors = pair_colors(len(pairs))
    fig = plt.figure(figsize=(21, 15), constrained_layout=True)
    shown = f"{R} Monte Carlo run{'s' if R > 1 else ''}" if N == R else f"{R} of {N} runs drawn"
    shown += ", run 0 bold" if R > 1 else ""
    if scenario.rta and rta_label:
        shown += f"; RTA preset {rta_label!r}"
    fig.suptitle(f"{title} ({shown})", fontsize=15)
    gs = fig.add_gridspec(3, 3)

    def lab(i):
        return f"agent {i + 1}"

    def starts(i):
        return np.asarray(arr["start"][i])

    def wps(i):
        return np.asarray(arr["waypoints"][i][: arr["n_waypoints"][i]])

    def style_of(r):
        return _BOLD if r == 0 else _FAINT

    # 3-D trajectory, equal aspect
    ax = fig.add_subplot(gs[0, 0], projection="3d")
    pts = [np.zeros((1, 3))]
    for r in _runs_order(R):
        pos = runs[r]["true"][..., :3]
        for i in range(A):
            full = np.vstack([starts(i), pos[:, i]])
            pts.append(full)
            ax.plot(*full.T, color=colors[i], label=lab(i) if r == 0 else None, **style_of(r))
    for i in range(A):
        ax.scatter(*starts(i), color=colors[i], marker="o", s=45, edgecolor="k")
        ax.scatter(*wps(i).T, color=colors[i], marker="x", s=50)
        pts.append(wps(i))
    ax.scatter([0], [0], [0], color="k", marker="*", s=120, label="chief")
    allp = np.vstack(pts)
    lo, hi = allp.min(0), allp.max(0)
    span = np.maximum(hi - lo, 1.0)
    ax.set_box_aspect(tuple(span))  # equal scale on x, y and z
    thin_3d_ticks(ax, span)
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_zlabel("z m")
    ax.set_title("trajectory (Hill frame, to scale)\no start, x waypoints")
    _legend_outside(ax)

    # planes (projections)
    for k, (a, b) in enumerate(((0, 1), (0, 2))):
        ax = fig.add_subplot(gs[0, 1 + k])
        for r in _runs_order(R):
            pos = runs[r]["true"][..., :3]
            for i in range(A):
                full = np.vstack([starts(i), pos[:, i]])
                ax.plot(
                    full[:, a],
                    full[:, b],
                    color=colors[i],
                    label=lab(i) if r == 0 else None,
                    **style_of(r),
                )
        for i in range(A):
            ax.scatter(*starts(i)[[a, b]], color=colors[i], marker="o", s=45, edgecolor="k")
            w = wps(i)
            ax.scatter(w[:, a], w[:, b], color=colors[i], marker="x", s=50)
        ax.add_patch(
            plt.Circle(
                (0, 0), r_c, color="k", alpha=0.12, label=f"r_c = {r_c:g} m (cross-section){ref}"
            )
        )
        ax.scatter([0], [0], color="k", marker="*", s=100, label="chief")
        ax.set_aspect("equal", adjustable="datalim")
        plane = "x-y" if b == 1 else "x-z"
        _style(
            ax,
            f"{_AXES[a]} m",
            f"{_AXES[b]} m",
            f"trajectory, {plane} projection\n(paths may cross the disc out of plane: "
            "see separations)",
        )

    # distance to current goal
    ax = fig.add_subplot(gs[1, 0])
    for r in _runs_order(R):
        tr = runs[r]
        d = np.linalg.norm(tr["obs"][..., :3] - tr["waypoint"], axis=-1)
        for i in range(A):
            ax.plot(
                tr["t"],
                np.where(tr["running"][:, i], d[:, i], np.nan),
                color=colors[i],
                label=lab(i) if r == 0 else None,
                **style_of(r),
            )
    ax.axhline(scenario.acceptance_radius, color="k", ls="--", lw=1, label="acceptance radius")
    _style(ax, "time s", "distance to current waypoint m", "distance to goal", log=True)

    # thrust per axis: one small panel per axis, agents by colour
    sub = gs[1, 1].subgridspec(3, 1, hspace=0.05)
    for k in range(3):
        ax = fig.add_subplot(sub[k])
        for r in _runs_order(R):
            tr = runs[r]
            for i in range(A):
                st = dict(style_of(r))
                st["lw"] = 0.9 if r == 0 else 0.4
                ax.plot(
                    tr["t"],
                    tr["applied"][:, i, k],
                    color=colors[i],
                    label=lab(i) if (r == 0 and k == 0) else None,
                    **st,
                )
        ax.axhline(f_c, color="k", lw=0.8, ls=":", label=f"+-f_c = {f_c:g} N" if k == 0 else None)
        ax.axhline(-f_c, color="k", lw=0.8, ls=":")
        ax.set_ylim(-1.3 * f_c, 1.3 * f_c)
        ax.set_ylabel(f"u_{'xyz'[k]} N")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.set_title("applied thrust per axis")
            _legend_outside(ax)
        if k < 2:
            ax.tick_params(labelbottom=False)
        else:
            ax.set_xlabel("time s")

    # speed: each tick's between-tick peak (the plant's envelope) while the agent runs, the
    # quantity the table's max_speed takes the maximum of
    ax = fig.add_subplot(gs[1, 2])
    for r in _runs_order(R):
        tr = runs[r]
        sp = np.where(tr["running"], tr["speed_envelope"], np.nan)
        for i in range(A):
            ax.plot(
                tr["t"], sp[:, i], color=colors[i], label=lab(i) if r == 0 else None, **style_of(r)
            )
    ax.axhline(v_c, color="r", ls="--", label=f"v_c = {v_c:g} m/s{ref}")
    _style(ax, "time s", "peak speed over the tick m/s", "speed (between-tick envelope)")

    # separations: the authority on r_c
    ax = fig.add_subplot(gs[2, 0])
    for r in _runs_order(R):
        tr = runs[r]
        pos = tr["true"][..., :3]
        for i in range(A):
            ax.plot(
                tr["t"],
                np.linalg.norm(pos[:, i], axis=-1),
                color=colors[i],
                label=f"{lab(i)} - chief" if r == 0 else None,
                **style_of(r),
            )
        for (i, j), c in zip(pairs, pcolors):
            ax.plot(
                tr["t"],
                np.linalg.norm(pos[:, i] - pos[:, j], axis=-1),
                color=c,
                ls="--",
                label=f"{lab(i)} - {lab(j)}" if r == 0 else None,
                **style_of(r),
            )
    ax.axhline(r_c, color="r", ls="-", lw=1.2, label=f"r_c = {r_c:g} m{ref}")
    _style(ax, "time s", "distance m (3-D)", "separations (true 3-D distances)", log=True)

    # RTA activity, or cumulative delta-v when the RTA is off
    ax = fig.add_subplot(gs[2, 1])
    if scenario.rta:
        for r in _runs_order(R):
            tr = runs[r]
            for i in range(A):
                ax.plot(
                    tr["t"],
                    tr["intervention"][:, i],
                    color=colors[i],
                    label=f"{lab(i)} |u - u_nom|" if r == 0 else None,
                    **style_of(r),
                )
        tr = runs[0]
        for i in range(A):
            ax.fill_between(
                tr["t"],
                0,
                tr["rta_active"][:, i] * f_c * 2,
                color=colors[i],
                alpha=0.12,
                step="post",
            )
        _style(ax, "time s", "intervention N (shaded: RTA active, run 0)", "RTA activity")
    else:
        for r in _runs_order(R):
            tr = runs[r]
            dt = np.diff(np.concatenate([[0.0], tr["t"]]))
            dv = np.cumsum(
                np.linalg.norm(tr["applied"], axis=-1) * dt[:, None] * tr["running"], axis=0
            )
            for i in range(A):
                ax.plot(
                    tr["t"],
                    dv[:, i],
                    color=colors[i],
                    label=lab(i) if r == 0 else None,
                    **style_of(r),
                )
        _style(ax, "time s", "cumulative delta-v m/s (1 kg)", "fuel (RTA off)")

    # summary text
    ax = fig.add_subplot(gs[2, 2])
    ax.axis("off")
    lines = []
    for k in METRICS:
        v = np.asarray(table[k], np.float64)
        v0 = float(v[0])
        txt = f"{v0:.2f}" if np.isfinite(v0) else ("n/a" if v0 == np.inf else "nan")
        if v.size > 1:
            f = v[np.isfinite(v)]
            rng = f"[{f.min():.2f}, {f.max():.2f}]" if f.size else "-"
            txt += f"  {rng}"
        lines.append(f"{k:<22} {txt}")
    head = "run 0" + (f"   [min, max over all {v.size} runs]" if v.size > 1 else "")
    ax.text(0.0, 1.0, head + "\n" + "\n".join(lines), va="top", family="monospace", fontsize=11)
    return fig
