"""The paper's experiment tables (SPEC section 6) and ours beside them."""

from __future__ import annotations

import math

from jaxsat.metrics import format_cell
from jaxsat.paper import EXPERIMENTS

__all__ = [
    "PAPER",
    "TABLE_METRICS",
    "format_compare_table",
    "format_experiment_table",
    "percent_diff",
]

#: Paper (Lei et al. 2025), tables of Exp 1-3: targets, time s, distance m, delta-v m/s.
PAPER = EXPERIMENTS

TABLE_METRICS = (
    ("targets_reached", "targets", "{:.2f}"),
    ("time_s", "time s", "{:.1f}"),
    ("distance_m", "distance m", "{:.1f}"),
    ("delta_v", "delta-v m/s", "{:.2f}"),
    ("min_separation_m", "min agent-agent m", "{:.1f}"),
    ("min_chief_distance_m", "min agent-chief m", "{:.1f}"),
    ("max_speed", "max speed m/s", "{:.2f}"),
    ("min_separation_certified_m", "cert. agent-agent m", "{:.3f}"),
    ("min_chief_distance_certified_m", "cert. agent-chief m", "{:.3f}"),
    ("max_speed_certified", "cert. max speed m/s", "{:.4f}"),
    ("rta_active_fraction", "RTA active frac", "{:.3f}"),
)

COLUMN_NAMES = {
    "baseline": "Training baseline",
    "cw": "CW (training dyn.)",
    "sim": "LINCS SIM (J2+async)",
    "cps": "LINCS CPS (emulated)",
}


def percent_diff(ours, paper):
    """100 (ours - paper) / paper, or None."""
    if ours is None or paper in (None, 0):
        return None
    return 100.0 * (ours - paper) / paper


def _fmt(v, fmt):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(v)


def format_experiment_table(exp: str, results: dict[str, dict]) -> str:
    """Text table for one experiment: per plant ours (mean +- SD), paper, diff %.

    A metric with non-finite runs prints ``nan (k/N)``; one that does not apply (a lone
    agent's separation) prints ``n/a``."""
    cols = [c for c in ("baseline", "cw", "sim", "cps") if c in results]
    paper = PAPER.get(exp, {})
    lines = [f"== {exp.upper()} =="]
    header = f"{'metric':<20}" + "".join(f" | {COLUMN_NAMES[c]:>34}" for c in cols)
    lines += [header, "-" * len(header)]
    sub = f"{'':<20}" + "".join(f" | {'ours (sd)':>16} {'paper':>9} {'diff%':>7}" for _ in cols)
    lines.append(sub)
    for name, label, fmt in TABLE_METRICS:
        if not any(name in results[c] for c in cols):
            continue
        row = f"{label:<20}"
        for c in cols:
            m = results[c].get(name)
            p = paper.get(c, {}).get(name)
            ours = format_cell(results[c], name, fmt)  # "nan (k/N)" when k runs failed
            d = None if results[c].get(f"{name}_nonfinite") else percent_diff(m, p)
            row += f" | {ours:>16} {_fmt(p, fmt):>9} {_fmt(d, '{:+.1f}'):>7}"
        lines.append(row)
    runs = ", ".join(f"{c}: {results[c].get('runs', '-')}" for c in cols)
    lines.append(f"(runs per column: {runs})")
    return "\n".join(lines)


def format_compare_table(exp: str, results: dict[str, dict[str, dict]], plants) -> str:
    """Several policies side by side on one experiment: results[policy][plant] -> summary.

    Columns: per plant, one per policy (mean (sd)); with both sim and cps, the rows
    ``CPS/SIM <metric> %`` give each policy's increase on the emulated lab over SIM."""
    names = list(results)
    cols = [(p, n) for p in plants for n in names if p in results[n]]
    width = max(12, *(len(n) for n in names))
    lines = [f"== {exp.upper()} =="]
    lines.append(f"{'plant':<20}" + "".join(f" | {p:>{width}}" for p, _ in cols))
    lines.append(f"{'policy':<20}" + "".join(f" | {n:>{width}}" for _, n in cols))
    lines.append("-" * len(lines[-1]))
    for name, label, fmt in TABLE_METRICS:
        if not any(name in results[n][p] for p, n in cols):
            continue
        cells = [format_cell(results[n][p], name, fmt) for p, n in cols]
        lines.append(f"{label:<20}" + "".join(f" | {c:>{width}}" for c in cells))
    if "sim" in plants and "cps" in plants:
        for name, label in (("time_s", "time"), ("distance_m", "distance"), ("delta_v", "dV")):
            row = f"{'CPS/SIM ' + label + ' %':<20}"
            for p, n in cols:
                r = results[n]
                sim, cps = r.get("sim", {}).get(name), r.get("cps", {}).get(name)
                d = percent_diff(cps, sim) if p == "cps" else None
                row += f" | {_fmt(d, '{:+.1f}'):>{width}}"
            lines.append(row)
    runs = ", ".join(f"{p}/{n}: {results[n][p].get('runs', '-')}" for p, n in cols)
    lines.append(f"(runs: {runs})")
    return "\n".join(lines)
