"""Write the stored reference results the regression guard (tests/test_regression.py) checks.

    python scripts/regression_reference.py [--out tests/data/reference_results.json]

The shipped policy ``ll_ppo`` on Exp 1-3 x {cw, sim} (the plant presets, RTA as each experiment
sets it, RUNS Monte Carlo runs, seed 0) and the training baseline (TRIALS fresh episodes, seed
0). Rerun it only when a change of the published numbers is intended, and say why in the
commit: the guard exists so that a refactor that moves a table fails CI instead.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: What the guard runs: small enough for CI, the same code paths as evaluate.py's tables.
RUNS = 2
TRIALS = 64
CASES = [(e, p) for e in ("exp1", "exp2", "exp3") for p in ("cw", "sim")]
OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference_results.json"


def compute() -> dict:
    """{"exp1/cw": summary, ..., "baseline": figures} for the shipped policy."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.baseline import run_baseline
    from jaxsat.experiment import run_scenario, summarize
    from jaxsat.scenarios import experiment

    policy = jaxsat.load_policy()
    out = {}
    for exp, plant in CASES:
        res = summarize(run_scenario(experiment(exp, plant), policy, runs=RUNS, seed=0))
        out[f"{exp}/{plant}"] = {k: float(v) for k, v in res.items() if _number(v)}
    base = run_baseline(policy, trials=TRIALS, seed=0)
    out["baseline"] = {k: float(v) for k, v in base.items() if _number(v)}
    return out


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT, help="where to write (JSON)")
    a = ap.parse_args(argv)
    from jaxsat.compile_cache import cpu_description

    cpu = cpu_description()
    data = {"runs": RUNS, "trials": TRIALS, "cpu": {k: cpu[k] for k in ("machine", "model")}}
    data["results"] = compute()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
