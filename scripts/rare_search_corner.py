#!/usr/bin/env python
"""Worst-case search against a known worst corner (docs/rare.md).

    python scripts/rare_search_corner.py [--config examples/rare_search_corner.toml] [--seeds 3]

Runs the config's gradient search (and random search at the same budget) for each seed and
the box's known worst corner (every factor at the bound that lengthens the path: the lowest
start offset, the largest waypoint scale) directly with ``run_scenario`` (not jaxsat.rare),
and prints the gap of each to the corner's metric.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="examples/rare_search_corner.toml")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import dataclasses

    import jaxsat
    from jaxsat.experiment import run_scenario
    from jaxsat.rare import load_rare_config, run_rare
    from jaxsat.scenarios import AgentSpec, experiment

    policy = jaxsat.load_policy()
    cfg0 = load_rare_config(args.config)
    p = {q.name: q for q in cfg0.perturb}
    dx, scale = p["start_offset_x"].a, p["waypoint_scale"].b
    base = experiment(cfg0.scenario, cfg0.plant)
    agents = tuple(
        AgentSpec(
            (a.start[0] + dx, a.start[1], a.start[2]),
            tuple(tuple(scale * np.asarray(w)) for w in a.waypoints),
        )
        for a in base.agents
    )
    best = float(run_scenario(base.replace(agents=agents), policy, runs=1)["distance_m"][0])
    print(f"corner start_offset_x = {dx:g}, waypoint_scale = {scale:g}: distance_m {best:.4f}")
    for seed in range(args.seeds):
        cfg = dataclasses.replace(cfg0, seed=seed)
        s = run_rare(cfg, policy, None, progress=False).summary
        gap = 100 * (s["worst_metric"] / best - 1)
        print(
            f"seed {seed}: search {s['worst_metric']:.4f} ({gap:+.3f}%)"
            f" at {s['worst']}, {s['runs']} runs ({s['gradient_runs']} gradient + "
            f"{s['restarts']} re-runs); random search {s['random_search_worst']:.4f} "
            f"({100 * (s['random_search_worst'] / best - 1):+.3f}%) at "
            f"{s['random_search_worst_at']}, {s['random_search_runs']} runs",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
