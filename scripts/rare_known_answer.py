#!/usr/bin/env python
"""The rare-event known-answer problem: truth by quadrature, ce and mc against it.

    python scripts/rare_known_answer.py [--budgets 2000 5000 10000 20000] [--seeds 5]

Exp 1 on the CW plant (deterministic), RTA off, start_offset_x ~ N(0, sigma^2). The truth is
computed without jaxsat.rare: the deterministic response S(x) = distance_m of one run at
offset x (``run_scenario``) on a grid, checked monotone, the crossing S(x*) = threshold found
by bisection on S, and p = integral of 1{S(x) > t} phi(x; 0, sigma) dx by scipy quadrature
over the event region (the half-line x < x*). Then ``evaluate.py rare``'s engine (ce and mc)
at each budget and seed; prints the truth, each run, and the table of ce's relative error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def response(policy, offsets, base_name="exp1"):
    """distance_m of one CW run of Exp 1 with each start offset along x (not jaxsat.rare)."""
    from jaxsat.experiment import run_scenario
    from jaxsat.scenarios import AgentSpec, experiment

    base = experiment(base_name, "cw")
    out = []
    for x in np.atleast_1d(offsets):
        a = base.agents[0]
        sc = base.replace(agents=(AgentSpec((a.start[0] + float(x), 0.0, 0.0), a.waypoints),))
        out.append(float(run_scenario(sc, policy, runs=1)["distance_m"][0]))
    return np.asarray(out)


def truth(policy, threshold: float, sigma: float, lo: float, hi: float, step: float = 0.25):
    """(p, x*) for P(distance_m > threshold), offset ~ N(0, sigma^2), by quadrature."""
    from scipy import integrate, stats

    grid = np.arange(lo, hi + step / 2, step)
    s = response(policy, grid)
    if not np.all(np.diff(s) < 0):
        raise RuntimeError("the response is not monotone on the grid: use a finer treatment")
    if not (s[0] > threshold > s[-1]):
        raise RuntimeError(f"threshold {threshold} is outside the response {s[-1]}..{s[0]}")
    k = int(np.nonzero(s > threshold)[0].max())  # S(grid[k]) > t >= S(grid[k+1])
    a, b = grid[k], grid[k + 1]
    for _ in range(40):  # bisection on the response itself (it may jump)
        m = 0.5 * (a + b)
        if response(policy, [m])[0] > threshold:
            a = m
        else:
            b = m
    xstar = 0.5 * (a + b)
    p, err = integrate.quad(lambda x: stats.norm.pdf(x, 0.0, sigma), -np.inf, xstar)
    return p, xstar, err


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="examples/rare_known_answer.toml")
    ap.add_argument("--budgets", type=int, nargs="+", default=[2000, 5000, 10000, 20000])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--mc", action="store_true", help="also mc at the largest budget")
    ap.add_argument("--min-sd", type=float, default=None, help="override [ce] min_sd")
    ap.add_argument("--rho", type=float, default=None, help="override [ce] rho")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.rare import load_rare_config, run_rare
    from jaxsat.validation import read_mapping_file

    policy = jaxsat.load_policy()
    raw = read_mapping_file(Path(args.config), "rare-event config")
    cfg0 = load_rare_config(args.config)
    c = cfg0.event.clauses[0]
    sigma = cfg0.perturb[0].b
    t0 = time.perf_counter()
    p_true, xstar, qerr = truth(policy, c.threshold, sigma, -8 * sigma, -2 * sigma)
    print(
        f"truth: P({c}) = {p_true:.6e} (x* = {xstar:.6f} m, z* = {xstar / sigma:.4f}, "
        f"quadrature error {qerr:.1e}; {time.perf_counter() - t0:.1f} s)"
    )
    rows, out = [], {"truth": p_true, "x_star": xstar, "ce": [], "mc": []}
    for budget in args.budgets:
        errs, cover = [], 0
        for seed in range(args.seeds):
            d = {**raw, "budget": budget, "seed": seed, "method": "ce"}
            ce = dict(d.get("ce", {}))
            ce["runs_per_level"] = min(ce.get("runs_per_level", 1000), budget // 4)
            if args.min_sd is not None:
                ce["min_sd"] = args.min_sd
            if args.rho is not None:
                ce["rho"] = args.rho
            d["ce"] = ce
            from jaxsat.rare import RareConfig

            cfg = RareConfig.from_dict(d)
            t1 = time.perf_counter()
            s = run_rare(cfg, policy, None, progress=False).summary
            el = time.perf_counter() - t1
            rel = s["p"] / p_true - 1
            ok = s["ci95"][0] <= p_true <= s["ci95"][1]
            cover += ok
            errs.append(rel)
            out["ce"].append({"budget": budget, "seed": seed, **{k: s[k] for k in _K}})
            print(
                f"ce budget {budget:>6} seed {seed}: p = {s['p']:.4e} [{s['ci95'][0]:.3e}, "
                f"{s['ci95'][1]:.3e}] rel.err {100 * rel:+6.1f}% covers {ok} runs {s['runs']} "
                f"levels {len(s['levels'])} ESS {s['ess']:.0f} ({el:.1f} s)",
                flush=True,
            )
        e = np.abs(errs)
        rows.append((budget, np.mean(e), np.max(e), cover, args.seeds))
    print("\n| budget (runs) | mean abs. rel. error | max abs. rel. error | 95% CI covers truth |")
    print("|---|---|---|---|")
    for b, me, mx, cv, n in rows:
        print(f"| {b:,} | {100 * me:.1f}% | {100 * mx:.1f}% | {cv}/{n} |")
    if args.mc:
        b = max(args.budgets)
        cfg = RareConfig.from_dict({**raw, "budget": b, "seed": 0, "method": "mc"})
        s = run_rare(cfg, policy, None, progress=False).summary
        out["mc"].append({"budget": b, **{k: s[k] for k in _K}})
        print(
            f"\nmc budget {b}: p = {s['p']:.4e}, {s['events']} events, Clopper-Pearson 95% "
            f"[{s['ci95'][0]:.3e}, {s['ci95'][1]:.3e}] (truth {p_true:.3e})"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


_K = ("p", "ci95", "runs", "ess", "events")

if __name__ == "__main__":
    sys.exit(main())
