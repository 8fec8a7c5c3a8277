"""The summary figure of a sweep table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsat.experiment import METRICS
from jaxsat.sweep.design import FACTORS, SweepDesign


def summary_figure(table, design: SweepDesign, path: str | Path) -> Path | None:
    """PNG grid: each metric (rows) against each factor with more than one level (columns).

    Few levels: mean +- SD per level over the runs; many (random designs): the runs as points
    and the mean of ten quantile bins. Without a varying factor: a histogram per metric.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    factors = [k for k in design.factor_names if len(np.unique(cols[k].astype(str))) > 1]
    metrics = [m for m in METRICS if np.isfinite(cols[m].astype(float)).any()]
    if not metrics:
        return None
    nc = max(1, len(factors))
    fig, axes = plt.subplots(
        len(metrics), nc, figsize=(3.2 * nc + 0.8, 2.2 * len(metrics)), squeeze=False
    )
    for i, m in enumerate(metrics):
        y = cols[m].astype(float)
        for j in range(nc):
            ax = axes[i, j]
            if not factors:
                ax.hist(y[np.isfinite(y)], bins=30, color="tab:blue")
                ax.set_xlabel(m, fontsize=7)
                continue
            f = factors[j]
            x = cols[f]
            numeric = FACTORS[f].kind in ("float", "int")
            levels = np.unique(x)
            if len(levels) <= 12 or not numeric:
                pos = levels.astype(float) if numeric else np.arange(len(levels))
                mu = [
                    np.nanmean(np.where(np.isfinite(y[x == lv]), y[x == lv], np.nan))
                    for lv in levels
                ]
                sd = [
                    np.nanstd(np.where(np.isfinite(y[x == lv]), y[x == lv], np.nan))
                    for lv in levels
                ]
                ax.errorbar(pos, mu, yerr=sd, fmt="o-", ms=3, capsize=2, lw=1)
                if not numeric:
                    ax.set_xticks(pos, [str(v) for v in levels], fontsize=7)
            else:
                xf = x.astype(float)
                ok = np.isfinite(y)
                ax.plot(xf[ok], y[ok], ".", ms=1.5, alpha=0.3, color="tab:gray")
                q = np.quantile(xf, np.linspace(0, 1, 11))
                bins = np.clip(np.searchsorted(q, xf, side="right") - 1, 0, 9)
                cx = [xf[bins == k].mean() for k in range(10) if (ok & (bins == k)).any()]
                cy = [y[ok & (bins == k)].mean() for k in range(10) if (ok & (bins == k)).any()]
                ax.plot(cx, cy, "o-", ms=3, color="tab:blue")
            if i == len(metrics) - 1:
                ax.set_xlabel(f, fontsize=8)
            if j == 0:
                ax.set_ylabel(m, fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle(f"sweep {design.name}: {len(y):,} runs", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / fig.get_figheight()))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
