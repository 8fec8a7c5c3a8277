"""Per-metric summaries over Monte Carlo runs that never hide a failed run.

``summarize(result, names)`` turns per-run arrays (``run_scenario``'s output) into, per metric

    name            mean over the finite runs (None when no run is finite)
    name_sd         SD over the same runs (population SD, as before)
    name_min        smallest finite value
    name_max        largest finite value
    name_nonfinite  runs whose value is NaN or +-inf (a failed run: always reported)
    name_runs       runs the mean, SD, min and max are over

plus ``runs`` (all runs) and ``not_applicable`` (names that have no value by construction,
e.g. the agent-agent separation of a lone agent: reported as None with 0 non-finite runs, not
as failed). ``nonfinite_report(results)`` lists the failed metrics of a nested results dict;
``format_cell`` is the table text of one metric (``nan (k/N)`` when k of N runs failed).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "NOT_APPLICABLE",
    "UNITS",
    "format_cell",
    "format_run_counts",
    "metric_label",
    "nonfinite_report",
    "not_applicable",
    "summarize",
    "summarize_values",
]

#: Units of the run metrics (labels of tables and figures).
UNITS = {
    "targets_reached": "",
    "time_s": "s",
    "distance_m": "m",
    "delta_v": "m/s",
    "min_separation_m": "m",
    "min_chief_distance_m": "m",
    "max_speed": "m/s",
    "min_separation_certified_m": "m",
    "min_chief_distance_certified_m": "m",
    "max_speed_certified": "m/s",
    "rta_active_fraction": "",
    "mean_intervention": "N",
}


def metric_label(m: str) -> str:
    """Metric name with its unit, e.g. 'time_s [s]'."""
    u = UNITS.get(m, "")
    return f"{m} [{u}]" if u else m


#: Metrics that do not exist for some scenarios: name -> minimum number of agents.
NOT_APPLICABLE = {"min_separation_m": 2, "min_separation_certified_m": 2}


def _n_agents(result: Mapping[str, Any]) -> int | None:
    for k in ("per_agent_targets", "per_agent_time_s"):
        if k in result:
            a = np.asarray(result[k])
            return int(a.shape[-1]) if a.ndim >= 1 else 1
    return None


def not_applicable(result: Mapping[str, Any], names: Iterable[str]) -> list[str]:
    """The metrics of ``names`` that have no value for this result (e.g. one agent)."""
    A = _n_agents(result)
    if A is None:
        return []
    return [n for n in names if n in NOT_APPLICABLE and A < NOT_APPLICABLE[n]]


def summarize_values(values) -> dict[str, float | int | None]:
    """mean, sd, min, max over the finite values; nonfinite count; runs counted."""
    v = np.asarray(values, np.float64).reshape(-1)
    ok = np.isfinite(v)
    f = v[ok]
    have = f.size > 0
    return {
        "mean": float(np.mean(f)) if have else None,
        "sd": float(np.std(f)) if have else None,
        "min": float(np.min(f)) if have else None,
        "max": float(np.max(f)) if have else None,
        "nonfinite": int((~ok).sum()),
        "runs": int(f.size),
    }


def summarize(result: Mapping[str, Any], names: Iterable[str]) -> dict[str, Any]:
    """Per-metric summary over runs (module docstring): keys name, name_sd, name_min, ...."""
    names = tuple(names)
    na = set(not_applicable(result, names))
    out: dict[str, Any] = {}
    total = None
    for k in names:
        v = np.asarray(result[k], np.float64).reshape(-1)
        total = v.size if total is None else total
        if k in na:
            s = {"mean": None, "sd": None, "min": None, "max": None, "nonfinite": 0, "runs": 0}
        else:
            s = summarize_values(v)
        out[k] = s["mean"]
        out[f"{k}_sd"] = s["sd"]
        out[f"{k}_min"] = s["min"]
        out[f"{k}_max"] = s["max"]
        out[f"{k}_nonfinite"] = s["nonfinite"]
        out[f"{k}_runs"] = s["runs"]
    out["runs"] = int(total or 0)
    out["not_applicable"] = sorted(na)
    return out


def nonfinite_report(results: Mapping[str, Any], path: tuple[str, ...] = ()) -> list[str]:
    """``"<metric> in k/N runs (<where>)"`` for every failed metric in a (nested) results dict."""
    out = []
    if not isinstance(results, Mapping):
        return out
    runs = results.get("runs")
    for key, val in results.items():
        if isinstance(val, Mapping):
            out += nonfinite_report(val, (*path, str(key)))
        elif key.endswith("_nonfinite") and isinstance(val, int) and val > 0:
            where = f" ({' '.join(path)})" if path else ""
            of = f"/{runs}" if isinstance(runs, int) else ""
            out.append(f"{key[: -len('_nonfinite')]} in {val}{of} runs{where}")
    return out


def format_cell(m: Mapping[str, Any], name: str, fmt: str, *, sd: bool = True) -> str:
    """Table text of one metric of a summary: mean (sd), ``nan (k/N)``, ``n/a`` or ``-``."""
    if name in (m.get("not_applicable") or ()):
        return "n/a"
    k = m.get(f"{name}_nonfinite") or 0
    if k:
        return f"nan ({k}/{m.get('runs', '?')})"
    v = m.get(name)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    s = fmt.format(v)
    d = m.get(f"{name}_sd")
    if sd and d not in (None, 0.0) and isinstance(d, float) and math.isfinite(d):
        s += f" ({fmt.format(d)})"
    return s


def format_run_counts(columns: Mapping[str, np.ndarray], names: Iterable[str]) -> list[str]:
    """One line per metric of per-run columns: mean, sd, min, max and runs counted / total."""
    lines = []
    for m in names:
        if m not in columns:
            continue
        v = np.asarray(columns[m], np.float64)
        s = summarize_values(v)
        unit = UNITS.get(m, "")
        label = f"{m}" + (f" [{unit}]" if unit else "")
        bad = f", {s['nonfinite']} non-finite" if s["nonfinite"] else ""
        if m in NOT_APPLICABLE and v.size and np.all(v == np.inf):
            lines.append(f"{label:>28}: n/a (one agent: no pair) ({v.size} runs)")
            continue
        if s["runs"] == 0:
            lines.append(f"{label:>28}: no finite value (0/{v.size} runs{bad})")
            continue
        lines.append(
            f"{label:>28}: mean {s['mean']:12.4f}  sd {s['sd']:10.4f}  min {s['min']:12.4f}  "
            f"max {s['max']:12.4f}  ({s['runs']}/{v.size} runs{bad})"
        )
    return lines
