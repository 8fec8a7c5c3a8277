"""The summary figure of a sweep table."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxsat.experiment import METRICS
from jaxsat.sweep.design import FACTORS, SweepDesign

MAX_BINS = 30

#: Units of factors whose doc does not end in ", <unit>" (RTAParams, Timing, ... fields).
_FACTOR_UNITS = {
    "r_c": "m",
    "v_c": "m/s",
    "a_c": "m/s^2",
    "f_c": "N",
    "mass": "kg",
    "g0": "1/s",
    "g1": "1/s",
    "g2": "1/s",
    "dt": "s",
    "beta": "N",
    "active_tol": "N",
    "waypoint_timeout": "s",
    "substep": "s",
    "period": "s",
    "jitter": "s",
    "latency": "s",
}


def _metric_label(m: str) -> str:
    """Metric name with its unit, e.g. 'time_s [s]'."""
    from jaxsat.metrics import UNITS

    u = UNITS.get(m, "")
    return f"{m} [{u}]" if u else m


def _factor_label(f: str) -> str:
    """Factor name with its unit (its doc's ', <unit>' tail or the table above), if any."""
    fac = FACTORS.get(f)
    unit = _FACTOR_UNITS.get(fac.attr.rsplit(".", 1)[-1] if fac else f, "")
    if fac and not unit and ", " in fac.doc:
        tail = fac.doc.rsplit(", ", 1)[1]
        unit = tail if len(tail) <= 8 else ""
    return f"{f} [{unit}]" if unit else f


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
    ax.set_xlabel(f"{_metric_label(m)} ({runs_label(v.size, n)})", fontsize=7)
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


def summary_figure(table, design: SweepDesign, path: str | Path) -> Path | None:
    """PNG grid: each metric (rows) against each factor with more than one level (columns).

    Few levels: mean +- SD per level over the runs; many (random designs): the runs as points
    and the mean of ten quantile bins. Without a varying factor: a histogram per metric, or a
    marker with the value where the metric is constant (or there is one run). Every panel uses
    the metric's finite values and says how many runs they are; metrics with no finite value
    are named in the title. Returns None (nothing written) if no metric has a finite value.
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
    if factors:  # metrics (rows) x varying factors (columns)
        nr, nc = len(metrics), len(factors)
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
            for j in range(nc):
                ax = axes[i, j]
                ax.tick_params(labelsize=6)
                f = factors[j]
                _against(ax, cols[f], y, f)
                if i == len(metrics) - 1:
                    ax.set_xlabel(_factor_label(f), fontsize=8)
                if j == 0:
                    ax.set_ylabel(
                        f"{_metric_label(m)}\n({runs_label(int(ok.sum()), n)})", fontsize=7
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
