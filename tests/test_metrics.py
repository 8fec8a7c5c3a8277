"""jaxsat.metrics: min/max/non-finite/run counts, n/a distinct from failed, table cells."""

from __future__ import annotations

import json
import math

import numpy as np

from jaxsat.metrics import (
    format_cell,
    format_run_counts,
    nonfinite_report,
    summarize,
    summarize_values,
)
from jaxsat.report.tables import format_experiment_table

NAMES = ("time_s", "min_separation_m", "delta_v")


def _result(A=2, time=(1.0, 2.0, np.nan, 4.0)):
    R = len(time)
    return {
        "time_s": np.asarray(time),
        "min_separation_m": np.full(R, np.inf) if A < 2 else np.linspace(60, 70, R),
        "delta_v": np.arange(R, dtype=float),
        "per_agent_targets": np.zeros((R, A), np.int32),
    }


def test_one_nan_run_is_counted_not_hidden():
    s = summarize(_result(), NAMES)
    assert s["runs"] == 4
    assert s["time_s_nonfinite"] == 1 and s["time_s_runs"] == 3
    assert math.isclose(s["time_s"], 7.0 / 3)  # mean over the finite runs
    assert s["time_s_min"] == 1.0 and s["time_s_max"] == 4.0
    assert s["delta_v_nonfinite"] == 0 and s["delta_v_min"] == 0.0 and s["delta_v_max"] == 3.0
    for k in NAMES:  # today's keys stay
        assert k in s and f"{k}_sd" in s
    json.dumps(s, allow_nan=False)
    assert nonfinite_report({"exp3": {"sim": s}}) == ["time_s in 1/4 runs (exp3 sim)"]
    assert format_cell(s, "time_s", "{:.1f}") == "nan (1/4)"


def test_lone_agent_separation_is_not_applicable_not_failed():
    s = summarize(_result(A=1, time=(1.0, 2.0)), NAMES)
    assert s["not_applicable"] == ["min_separation_m"]
    assert s["min_separation_m"] is None and s["min_separation_m_nonfinite"] == 0
    assert s["min_separation_m_runs"] == 0
    assert nonfinite_report({"x": s}) == []
    assert format_cell(s, "min_separation_m", "{:.1f}") == "n/a"
    # two agents whose separation is NaN: that is a failure
    r = _result(A=2, time=(1.0, 2.0))
    r["min_separation_m"] = np.array([np.nan, 55.0])
    s2 = summarize(r, NAMES)
    assert s2["min_separation_m_nonfinite"] == 1 and s2["not_applicable"] == []


def test_summarize_values_all_nonfinite():
    s = summarize_values([np.nan, np.inf])
    assert s == {"mean": None, "sd": None, "min": None, "max": None, "nonfinite": 2, "runs": 0}


def test_experiment_table_prints_nan_k_of_n_and_na():
    s = summarize(_result(A=1, time=(1.0, np.nan, 3.0)), ("time_s", "min_separation_m"))
    text = format_experiment_table("exp1", {"sim": s})
    row = next(ln for ln in text.splitlines() if ln.startswith("time s"))
    assert "nan (1/3)" in row
    sep = next(ln for ln in text.splitlines() if ln.startswith("min agent-agent"))
    assert "n/a" in sep


def test_sweep_run_counts_lines():
    cols = {
        "time_s": np.array([1.0, np.nan, 3.0, 5.0]),
        "min_separation_m": np.full(4, np.inf),
        "delta_v": np.array([1.0, 2.0, 3.0, 4.0]),
    }
    lines = format_run_counts(cols, ("time_s", "min_separation_m", "delta_v"))
    assert "(3/4 runs, 1 non-finite)" in lines[0] and "time_s [s]" in lines[0]
    assert "n/a" in lines[1]
    assert "(4/4 runs)" in lines[2] and "max       4.0000" in lines[2]
