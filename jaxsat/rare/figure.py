"""Figures of a rare-event result: the failure region with each level's sampling distribution
(mc/ce), and the worst trajectory found (search)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsat.rare.engine import RareResult

__all__ = ["rare_figure", "influence"]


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


def rare_figure(res: RareResult, path: str | Path, policy=None) -> Path:
    """Write the figure of `res` to `path` (PNG); search needs the policy to re-run the worst
    case with its trajectory."""
    if res.summary["method"] == "search":
        return _search_figure(res, path, policy)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = res.config
    s = res.summary
    names = cfg.factor_names
    order = np.argsort(-influence(res))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.5, 6))
    cmap = plt.get_cmap("viridis")
    n_st = len(res.stages)
    try:
        if len(names) >= 2:
            i, j = order[:2]
            pi, pj = cfg.perturb[i], cfg.perturb[j]
            for k, st in enumerate(res.stages):
                c = cmap(k / max(n_st - 1, 1))
                lab = st.name
                ax.plot(st.x[~st.hit, i], st.x[~st.hit, j], ".", ms=2, color=c, alpha=0.35)
                ex, ey = _ellipse((pi, pj), st.mu[[i, j]], st.sd[[i, j]])
                ax.plot(ex, ey, "-", color=c, lw=1.5, label=f"{lab}: 2-sd sampling region")
            xs = np.concatenate([st.x[st.hit] for st in res.stages])
            if xs.size:
                ax.plot(xs[:, i], xs[:, j], "x", ms=4, color="tab:red", label="event runs")
            ax.set_xlabel(names[i])
            ax.set_ylabel(names[j])
            others = [names[k] for k in order[2:]]
            if others:
                ax.text(
                    0.01,
                    0.01,
                    "other factors: " + ", ".join(others),
                    transform=ax.transAxes,
                    fontsize=7,
                )
        else:  # one factor: the score against it, each level's threshold and density
            for k, st in enumerate(res.stages):
                c = cmap(k / max(n_st - 1, 1))
                ok = np.isfinite(st.score)
                ax.plot(st.x[ok, 0], st.score[ok], ".", ms=2, color=c, label=st.name)
            for lv in s.get("levels", []):
                if "score_level" in lv:
                    ax.axhline(lv["score_level"], color="gray", lw=0.6, ls=":")
            ax.axhline(0.0, color="tab:red", lw=1.2, label="event boundary (score 0)")
            ax.set_xlabel(names[0])
            ax.set_ylabel("event score (>= 0: event)")
            ax2 = ax.twinx()
            for k, st in enumerate(res.stages):
                c = cmap(k / max(n_st - 1, 1))
                lo, hi = st.x[:, 0].min(), st.x[:, 0].max()
                g = np.linspace(lo, hi, 200)
                p = cfg.perturb[0]
                if p.dist == "normal":
                    m, sd = p.a + p.b * st.mu[0], p.b * st.sd[0]
                    ax2.plot(g, np.exp(-0.5 * ((g - m) / sd) ** 2) / sd, "-", color=c, lw=0.8)
            ax2.set_yticks([])
        lo, hi = s["ci95"]
        ax.set_title(
            f"{cfg.name}: P({s['event']}) = {s['p']:.3g} [{lo:.3g}, {hi:.3g}]\n"
            f"{s['method']}, {s['runs']:,} runs, ESS {s['ess']:.0f}",
            fontsize=9,
        )
        ax.legend(fontsize=6, loc="best")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def _search_figure(res: RareResult, path, policy) -> Path:
    from jaxsat.experiment import run_scenario
    from jaxsat.report.figures import plot_run
    from jaxsat.sweep.plan import plan
    from jaxsat.sweep.program import run_keys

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
    return plot_run(tr, g.scenario, path, title=title, **kw)
