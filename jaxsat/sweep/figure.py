"""The summary figure of a sweep table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsat.experiment import METRICS
from jaxsat.metrics import metric_label
from jaxsat.sweep.design import FACTORS, SweepDesign
from jaxsat.sweep.factors import factor_label

MAX_BINS = 30


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def runs_label(n_finite: int, n: int) -> str:
    """How many runs a metric's statistics are over: '128 runs' or '120/128 runs finite'."""
    return f"{n:,} run{'s' * (n != 1)}" if n_finite == n else f"{n_finite:,}/{n:,} runs finite"


def _hist_edges(v: np.ndarray) -> np.ndarray | None:
    """Histogram bin edges for the finite values v, or None when they are (numerically) one
    value: a constant metric, a single run, or a spread too small for finite-sized bins."""
    lo, hi = float(v.min()), float(v.max())
    if v.size < 2 or not hi > lo:
        return None
    k = int(min(MAX_BINS, np.unique(v).size))
    edges = np.linspace(lo, hi, k + 1)
    if not np.all(np.diff(edges) > 0) or np.unique(edges).size != edges.size:
        return None
    return edges


def _distribution(ax, v: np.ndarray, m: str, n: int):
    """One metric without a varying factor: a histogram, or a marker and a note if constant."""
    from matplotlib.ticker import MaxNLocator

    edges = _hist_edges(v)
    if edges is not None:
        ax.hist(v, bins=edges, color="tab:blue")
    else:  # one value: a single stem at it, with the value written out
        x = float(v[0])
        pad = max(abs(x) * 0.05, 1e-3)
        ax.vlines(x, 0, v.size, color="tab:blue", lw=2)
        ax.plot([x], [v.size], "o", ms=5, color="tab:blue")
        ax.set_xlim(x - pad, x + pad)
        ax.set_xticks([x], [_fmt(x)])
        ax.set_ylim(0, v.size * 1.35)
        lo, hi = float(v.min()), float(v.max())
        if v.size == 1:
            note = f"1 run: {_fmt(x)}"
        elif lo == hi:
            note = f"all {v.size:,} runs: {_fmt(x)}"
        else:  # a spread below what bins can resolve
            note = f"{v.size:,} runs: {_fmt(x)} (spread {hi - lo:.1e})"
        ax.text(0.5, 0.9, note, transform=ax.transAxes, ha="center", va="top", fontsize=7)
    ax.set_xlabel(f"{metric_label(m)} ({runs_label(v.size, n)})", fontsize=7)
    ax.set_ylabel("runs", fontsize=7)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))


def _against(ax, x: np.ndarray, y: np.ndarray, f: str):
    """One metric against one varying factor (finite values only)."""
    numeric = FACTORS[f].kind in ("float", "int")
    ok = np.isfinite(y)
    levels = np.unique(x)
    if len(levels) <= 12 or not numeric:
        pos_all = levels.astype(float) if numeric else np.arange(len(levels), dtype=float)
        pos, mu, sd = [], [], []
        for p, lv in zip(pos_all, levels, strict=True):
            v = y[ok & (x == lv)]
            if v.size:
                pos.append(p)
                mu.append(v.mean())
                sd.append(v.std())
        ax.errorbar(pos, mu, yerr=sd, fmt="o-", ms=3, capsize=2, lw=1)
        if not numeric:
            ax.set_xticks(pos_all, [str(v) for v in levels], fontsize=7)
    else:
        xf = x.astype(float)
        ax.plot(xf[ok], y[ok], ".", ms=1.5, alpha=0.3, color="tab:gray")
        q = np.quantile(xf, np.linspace(0, 1, 11))
        bins = np.clip(np.searchsorted(q, xf, side="right") - 1, 0, 9)
        cx = [xf[ok & (bins == k)].mean() for k in range(10) if (ok & (bins == k)).any()]
        cy = [y[ok & (bins == k)].mean() for k in range(10) if (ok & (bins == k)).any()]
        ax.plot(cx, cy, "o-", ms=3, color="tab:blue")


#: a numeric factor with more levels than this is binned (quantiles) on a heatmap axis
HEAT_LEVELS = 8


def _cells(x: np.ndarray, numeric: bool):
    """(cell index per run, cell labels) of one factor's values on a heatmap axis."""
    levels = np.unique(x)
    if not numeric or len(levels) <= HEAT_LEVELS:
        idx = np.searchsorted(levels, x)
        return idx, [f"{v:.4g}" if numeric else str(v) for v in levels]
    xf = x.astype(float)
    q = np.unique(np.quantile(xf, np.linspace(0, 1, HEAT_LEVELS + 1)))
    idx = np.clip(np.searchsorted(q, xf, side="right") - 1, 0, len(q) - 2)
    return idx, [f"{a:.3g}-{b:.3g}" for a, b in zip(q[:-1], q[1:], strict=True)]


def interaction_means(x1, x2, y, numeric=(True, True)):
    """Mean of the finite y in each (x2 cell, x1 cell): (array (n2, n1), labels1, labels2);
    NaN where a cell has no finite run."""
    i1, lab1 = _cells(x1, numeric[0])
    i2, lab2 = _cells(x2, numeric[1])
    out = np.full((len(lab2), len(lab1)), np.nan)
    ok = np.isfinite(y)
    for a in range(len(lab2)):
        for b in range(len(lab1)):
            v = y[ok & (i2 == a) & (i1 == b)]
            if v.size:
                out[a, b] = v.mean()
    return out, lab1, lab2


def _heatmap(fig, ax, x1, x2, y, f1: str, f2: str, m: str):
    """The mean of metric m over each combination of two factors' levels, annotated."""
    num = tuple(FACTORS[f].kind in ("float", "int") for f in (f1, f2))
    z, lab1, lab2 = interaction_means(x1, x2, y, num)
    im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(lab1)), lab1, fontsize=6, rotation=30)
    ax.set_yticks(range(len(lab2)), lab2, fontsize=6)
    ax.set_ylabel(factor_label(f2), fontsize=7)
    if z.size <= 64:
        for (a, b), v in np.ndenumerate(z):
            if np.isfinite(v):
                ax.text(b, a, f"{v:.3g}", ha="center", va="center", fontsize=6, color="w")
    cb = fig.colorbar(im, ax=ax)
    cb.set_label(f"mean {metric_label(m)}", fontsize=6)
    cb.ax.tick_params(labelsize=6)
    return im


def summary_figure(table, design: SweepDesign, path: str | Path) -> Path | None:
    """PNG grid: each metric (rows) against each factor with more than one level (columns).

    Few levels: mean +- SD per level over the runs (the SD spans the other factors' levels
    too: a marginal view); many (random designs): the runs as points and the mean of ten
    quantile bins. With two or more varying factors a last column shows the interaction of
    the first two: a heatmap of the metric's mean over each combination of their levels
    (numeric factors with many levels in quantile bins). Without a varying factor: a histogram
    per metric, or a marker with the value where the metric is constant (or there is one run).
    Every panel uses the metric's finite values and says how many runs they are; metrics with
    no finite value are named in the title. Returns None (nothing written) if no metric has a
    finite value.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    n = table.num_rows
    fixed, factors = [], []
    for k in design.factor_names:
        lv = np.unique(cols[k].astype(str))
        (factors if len(lv) > 1 else fixed).append((k, lv))
    factors = [k for k, _ in factors]
    y_of = {m: cols[m].astype(float) for m in METRICS}
    metrics = [m for m in METRICS if np.isfinite(y_of[m]).any()]
    if not metrics:
        return None
    pair = factors[:2] if len(factors) >= 2 else None
    if factors:  # metrics (rows) x varying factors (columns) (+ the first two's interaction)
        nr, nc = len(metrics), len(factors) + (pair is not None)
    else:  # one panel per metric, three to a row
        nc = min(3, len(metrics))
        nr = -(-len(metrics) // nc)
    fig, axes = plt.subplots(nr, nc, figsize=(3.2 * nc + 0.8, 2.2 * nr), squeeze=False)
    try:
        if not factors:
            for k, ax in enumerate(axes.flat):
                if k < len(metrics):
                    y = y_of[metrics[k]]
                    _distribution(ax, y[np.isfinite(y)], metrics[k], n)
                    ax.tick_params(labelsize=6)
                else:
                    ax.set_visible(False)
        for i, m in enumerate(metrics if factors else ()):
            y = y_of[m]
            ok = np.isfinite(y)
            if pair is not None:
                ax = axes[i, nc - 1]
                _heatmap(fig, ax, cols[pair[0]], cols[pair[1]], y, pair[0], pair[1], m)
                if i == 0:
                    ax.set_title(f"mean over {pair[0]} x {pair[1]}", fontsize=7)
                if i == len(metrics) - 1:
                    ax.set_xlabel(factor_label(pair[0]), fontsize=8)
            for j in range(len(factors)):
                ax = axes[i, j]
                ax.tick_params(labelsize=6)
                f = factors[j]
                _against(ax, cols[f], y, f)
                if i == 0:
                    ax.set_title("mean +- SD (all other factors pooled)", fontsize=7)
                if i == len(metrics) - 1:
                    ax.set_xlabel(factor_label(f), fontsize=8)
                if j == 0:
                    ax.set_ylabel(
                        f"{metric_label(m)}\n({runs_label(int(ok.sum()), n)})", fontsize=7
                    )
        title = f"sweep {design.name}: {n:,} run{'s' * (n != 1)}"
        if fixed:
            title += "; " + ", ".join(f"{k} = {lv[0]}" for k, lv in fixed)
        lines = [title]
        absent = [m for m in METRICS if m not in metrics]
        if absent:
            lines.append("no finite value (not shown): " + ", ".join(absent))
        fig.suptitle("\n".join(lines), fontsize=9)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.18 * len(lines) / fig.get_figheight()))
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path
