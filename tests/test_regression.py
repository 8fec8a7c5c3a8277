"""Regression guard: the shipped policy's published tables, recomputed, against stored results.

tests/data/reference_results.json holds Exp 1-3 x {cw, sim} (2 Monte Carlo runs each, seed 0)
and the training baseline (64 episodes, seed 0), written by scripts/regression_reference.py.
A refactor that moves a number beyond these tolerances fails here, not in a reader's hands:

- cw (deterministic): every mean, min and max within 1e-5 relative (rounding differences
  between CPUs' vector units stay below 1e-6 in these closed loops);
- sim (timing jitter, J2): within 1e-3 relative of the value (same seeds, same draws; the
  float32 policy's rounding is amplified by the asynchronous ticks);
- baseline: success rate exact, per-metre figures within 1e-5 relative;
- counts (runs, non-finite runs) exact. Standard deviations of two runs are not compared.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import regression_reference  # noqa: E402

STORED = json.loads((ROOT / "tests" / "data" / "reference_results.json").read_text())
TOL = {"cw": 1e-5, "sim": 1e-3, "baseline": 1e-5}
EXACT = ("success_rate", "successes", "trials")


def _compared(name: str) -> bool:
    return not (name.endswith("_sd") or name.endswith("_sd_m"))


def _tolerance(case: str) -> float:
    return TOL["baseline"] if case == "baseline" else TOL[case.split("/")[1]]


@pytest.fixture(scope="module")
def recomputed():
    assert STORED["runs"] == regression_reference.RUNS
    assert STORED["trials"] == regression_reference.TRIALS
    return regression_reference.compute()


@pytest.mark.parametrize("case", sorted(STORED["results"]))
def test_published_numbers_hold(recomputed, case):
    want, got = STORED["results"][case], recomputed[case]
    assert set(got) == set(want), f"{case}: metric names changed"
    rel = _tolerance(case)
    bad = []
    for name, ref in want.items():
        if not _compared(name):
            continue
        val = got[name]
        if math.isnan(ref) or math.isnan(val):
            ok = math.isnan(ref) and math.isnan(val)
        elif name.endswith(("_runs", "_nonfinite")) or name in EXACT:
            ok = val == ref
        else:
            ok = abs(val - ref) <= rel * abs(ref) + 1e-9
        if not ok:
            bad.append(f"{name}: stored {ref!r}, now {val!r}")
    assert not bad, f"{case} drifted beyond {rel:g} relative:\n" + "\n".join(bad)
