"""Figures of a rare-event result: the failure region with each level's sampling distribution
(mc/ce), and the worst trajectory found (search)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jaxsat.experiment import run_scenario
from jaxsat.metrics import UNITS
from jaxsat.rare.engine import RareResult
from jaxsat.report.figures import figure_run, plt
from jaxsat.sweep.factors import factor_label
from jaxsat.sweep.plan import plan
from jaxsat.sweep.program import run_keys

__all__ = ["influence", "rare_figure", "rare_level_figure", "rare_search_figure"]


def influence(res: RareResult) -> np.ndarray:
    """How much each factor drives the event (larger: more): for ce the shift of the last
    sampling distribution's latent mean; for mc |corr(score, z_j)| over the finite scores."""
    st = res.stages[-1]
    if res.summary["method"] == "ce":
        return np.abs(st.mu)
    z, s = st.z, st.score
    ok = np.isfinite(s)
    out = []
    for j in range(z.shape[1]):
        zz, ss = z[ok, j], s[ok]
        c = np.corrcoef(zz, ss)[0, 1] if ss.std() > 0 and zz.std() > 0 else 0.0
        out.append(abs(c) if np.isfinite(c) else 0.0)
    return np.asarray(out)


def _ellipse(p, mu, sd, k=2.0, n=200):
    """Points of the latent ellipse mu +- k sd mapped to the factor's physical values."""
    th = np.linspace(0, 2 * np.pi, n)
    return [q.to_x(m + k * s * f(th)) for q, m, s, f in zip(p, mu, sd, (np.cos, np.sin))]


def _score_label(event) -> str:
    if len(event.clauses) > 1:
        return "event score: largest relative margin past a threshold (>= 0: event)"
    c = event.clauses[0]
    unit = UNITS.get(c.metric, "")
    return (
        f"event score: {c.metric} margin past {c.threshold:g}"
        + (f" [{unit}]" if unit else "")
        + " (>= 0: event)"
    )


def rare_figure(res: RareResult, path: str | Path, policy=None) -> Path:
    """Write the figure of `res` to `path` (PNG); search needs the policy to re-run the worst
    case with its trajectory."""
    if res.summary["method"] == "search":
        return _search_figure(res, path, policy)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = rare_level_figure(res)
    fig.savefig(path, dpi=110)
    return path


def rare_level_figure(res: RareResult) -> Figure:
    """The mc/ce figure (a matplotlib Figure, no pyplot state): with two or more factors the
    two most influential ones, each level's samples and its 2-sd sampling region, the event
    runs; with one factor the event score against it, each level's threshold and sampling
    density. The estimate, its interval and any warning of the engine are on the figure."""
    cfg = res.config
    s = res.summary
    names = cfg.factor_names
    order = np.argsort(-influence(res))
    fig = Figure(figsize=(7.5, 6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    cmap = matplotlib.colormaps["viridis"]
    n_st = len(res.stages)

    def shade(k):
        return cmap(k / max(n_st - 1, 1))

    def final(k):  # the last level's samples drawn as strongly as the others
        return {"ms": 3, "alpha": 0.8} if k == n_st - 1 else {"ms": 2, "alpha": 0.35}

    if len(names) >= 2:
        i, j = order[:2]
        pi, pj = cfg.perturb[i], cfg.perturb[j]
        for k, st in enumerate(res.stages):
            c = shade(k)
            ax.plot(st.x[~st.hit, i], st.x[~st.hit, j], ".", color=c, **final(k))
            ex, ey = _ellipse((pi, pj), st.mu[[i, j]], st.sd[[i, j]])
            ax.plot(ex, ey, "-", color=c, lw=1.5, label=f"{st.name}: 2-sd sampling region")
        xs = np.concatenate([st.x[st.hit] for st in res.stages])
        if xs.size:
            ax.plot(xs[:, i], xs[:, j], "x", ms=4, color="tab:red", label="event runs")
        ax.set_xlabel(factor_label(names[i]))
        ax.set_ylabel(factor_label(names[j]))
        others = [names[k] for k in order[2:]]
        if others:
            ax.text(
                0.01,
                0.01,
                "other factors: " + ", ".join(others),
                transform=ax.transAxes,
                fontsize=7,
            )
        handles, labels = ax.get_legend_handles_labels()
    else:  # one factor: the score against it, each level's threshold and density
        for k, st in enumerate(res.stages):
            ok = np.isfinite(st.score)
            ax.plot(
                st.x[ok, 0], st.score[ok], ".", color=shade(k), label=f"{st.name}: runs", **final(k)
            )
        for n, lv in enumerate(lv for lv in s.get("levels", []) if "score_level" in lv):
            ax.axhline(
                lv["score_level"],
                color="gray",
                lw=0.8,
                ls=":",
                label="ce level thresholds" if n == 0 else None,
            )
        ax.axhline(0.0, color="tab:red", lw=1.2, label="event boundary (score 0)")
        ax.set_xlabel(factor_label(names[0]))
        ax.set_ylabel(_score_label(cfg.event))
        ax2 = ax.twinx()
        p = cfg.perturb[0]
        for k, st in enumerate(res.stages):
            if p.dist != "normal":
                continue
            g = np.linspace(st.x[:, 0].min(), st.x[:, 0].max(), 200)
            m, sd = p.a + p.b * st.mu[0], p.b * st.sd[0]
            ax2.plot(
                g,
                np.exp(-0.5 * ((g - m) / sd) ** 2) / sd,
                "-",
                color=shade(k),
                lw=0.9,
                label=f"{st.name}: sampling density (right axis, relative)",
            )
        ax2.set_yticks([])
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = h1 + h2, l1 + l2
    lo, hi = s["ci95"]
    ax.set_title(
        f"{cfg.name}: P({s['event']}) = {s['p']:.3g} [{lo:.3g}, {hi:.3g}] (95%)\n"
        f"{s['method']}, {s['runs']:,} runs, ESS {s['ess']:.0f}",
        fontsize=9,
    )
    if s.get("warning"):
        fig.text(
            0.5,
            0.005,
            "warning: " + s["warning"],
            color="tab:red",
            ha="center",
            va="bottom",
            fontsize=7,
            wrap=True,
        )
    ax.legend(handles, labels, fontsize=6, loc="best")
    fig.tight_layout(rect=(0, 0.05 if s.get("warning") else 0, 1, 1))
    return fig


def _search_figure(res: RareResult, path, policy) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = rare_search_figure(res, policy)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def rare_search_figure(res: RareResult, policy):
    """The search figure: the worst case found, re-run with its trajectory (``figure_run``)."""
    if policy is None:
        raise ValueError("rare_figure: the search figure needs the policy")
    cfg, s = res.config, res.summary
    x = np.array([[s["worst"][k] for k in cfg.factor_names]])
    g = plan(cfg.sweep_design(1), cfg.points(x))[0]
    plant, rta, _ = g.run(0)
    keys = run_keys(cfg.level_seed(0), np.arange(1))
    tr = run_scenario(g.scenario, policy, plant=plant, rta=rta, trajectory=True, keys=keys)
    worst = ", ".join(f"{k} = {v:.4g}" for k, v in s["worst"].items())
    title = (
        f"{cfg.name}: worst case of {s['metric']} ({s['direction']}) found by search: "
        f"{s['worst_metric']:.5g} (random search: {s['random_search_worst']:.5g})\n{worst}"
    )
    kw = {}
    if rta is not None:
        kw = {"r_c": float(rta.params.r_c), "v_c": float(rta.params.v_c)}
    return figure_run(tr, g.scenario, title=title, **kw)
