"""Which lab effect drives the CPS Exp-3 degradation: an ablation over the emulated lab's
effects for the pure, default and robust RTA filters (docs/rta.md, "CPS ablation").

    python scripts/rta_ablation.py [--runs 4] [--filters pure default robust]

For each lab configuration (every effect on; none: PD tracking only; each effect alone:
0.1 s action latency and +-0.1 s jitter of the SIM timing, motion-capture noise and latency,
tracking (thrust) lag, gusts) it runs CPS Exp 2 (no RTA) and CPS Exp 3 with each filter
(fitted to the configuration's plant), ``--runs`` Monte Carlo runs each, and prints one
Markdown row per filter: Exp 3 / Exp 2 ratios of the mean time, distance and delta-v (the
paper's CPS: x2.39, x2.10, x2.32), targets (min over runs), min distance to the chief and
between agents (between-tick envelope, min over runs), peak speed (max over runs: envelope,
and in brackets at tick ends, i.e. the fed-back state).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from cps_disturbance import CONFIGS, ablated  # scripts/ is on sys.path when run as a script


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--filters", nargs="+", default=["pure", "default", "robust"])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS))
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.experiment import make_filter, make_plant, run_scenario
    from jaxsat.scenarios import experiment

    pol = jaxsat.load_policy()
    head = "| lab effects | filter | time x | dist x | dV x | targets min | chief min m"
    print(head + " | agents min m | speed max m/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("| paper CPS Exp 3 / Exp 2 | - | 2.39 | 2.10 | 2.32 | 8 | - | - | - |")
    t0 = time.perf_counter()
    for name in a.configs:
        e2, e3 = experiment("exp2", "cps"), experiment("exp3", "cps")
        plant = ablated(make_plant(e2), CONFIGS[name])
        r2 = run_scenario(e2, pol, runs=a.runs, seed=a.seed, plant=plant)
        for f in a.filters:
            r3 = run_scenario(
                e3, pol, runs=a.runs, seed=a.seed, plant=plant, rta=make_filter(e3, f, plant)
            )
            ratio = [np.mean(r3[k]) / np.mean(r2[k]) for k in ("time_s", "distance_m", "delta_v")]
            tg, ch = int(np.min(r3["targets_reached"])), np.min(r3["min_chief_distance_m"])
            sep, sp = np.min(r3["min_separation_m"]), np.max(r3["max_speed"])
            sp_tick = np.max(r3["max_speed_tick"])
            print(
                f"| {name} | {f} | {ratio[0]:.2f} | {ratio[1]:.2f} | {ratio[2]:.2f} | {tg} | "
                f"{ch:.1f} | {sep:.1f} | {sp:.2f} ({sp_tick:.2f}) |",
                flush=True,
            )
    print(f"\n{a.runs} runs per cell, seed {a.seed}, {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
