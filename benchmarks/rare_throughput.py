"""Runs/s of the rare-event engine beside the sweep engine on the same program, side by side.

    python benchmarks/rare_throughput.py [--plant cw|sim] [--runs 4096] [--repeats 3]

One process: the sweep engine (``run_sweep`` on a random design over the config's factors)
and the rare engine (``run_rare`` with method mc, and ce with its levels) on the same
compiled chunk program (same scenario, plant, filter, block), each warmed up once (compile
excluded), then timed alternately ``--repeats`` times; prints the median runs/s of each and
the ratios to the sweep engine. The rare engine's extra work is drawing the samples, planning
explicit points and the estimator; the runs are the sweep engine's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from jaxsat import compile_cache  # noqa: E402  (imports no jax)


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", choices=("cw", "sim"), default="cw")
    ap.add_argument("--runs", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--block", type=int, default=512)
    compile_cache.add_option(ap)
    args = ap.parse_args(argv)
    compile_cache.configure(enabled=not args.no_cache)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxsat
    from jaxsat.rare import RareConfig, run_rare
    from jaxsat.sweep import SweepDesign, run_sweep

    policy = jaxsat.load_policy()
    n, b = args.runs, args.block
    if args.plant == "cw":
        scen, rta, label = "exp1", "off", "Exp 1, CW plant, RTA off"
        perturb = {"start_offset_x": {"dist": "normal", "mean": 0.0, "sd": 10.0}}
        sweep_f = {"start_offset_x": {"min": -30.0, "max": 30.0}}
        event = "distance_m > 2279.0"
    else:
        scen, rta, label = "exp3", "default", "Exp 3, SIM plant, default RTA"
        perturb = {
            "start_offset_x": {"dist": "normal", "mean": 0.0, "sd": 10.0},
            "waypoint_scale": {"dist": "uniform", "min": 0.9, "max": 1.1},
        }
        sweep_f = {
            "start_offset_x": {"min": -30.0, "max": 30.0},
            "waypoint_scale": {"min": 0.9, "max": 1.1},
        }
        event = "max_speed > 3.05"
    base = {
        "name": "bench",
        "scenario": scen,
        "plant": args.plant,
        "rta": rta,
        "event": event,
        "budget": n,
        "block": b,
        "perturb": perturb,
    }
    fixed = {"plant": [args.plant], "rta": [rta != "off"]}
    design = SweepDesign.from_dict(
        {
            "name": "bench",
            "scenario": scen,
            "design": "random",
            "samples": n,
            "block": b,
            "chunk": b,
            "factors": {**fixed, **sweep_f},
        }
    )
    mc = RareConfig.from_dict({**base, "method": "mc"})
    lvl = max(b, (n // 4) // b * b)
    ce = RareConfig.from_dict(
        {**base, "method": "ce", "ce": {"runs_per_level": lvl, "final_runs": lvl, "max_levels": 3}}
    )

    def t_sweep():
        t = time.perf_counter()
        run_sweep(design, policy, None, chunk=b, progress=False)
        return n / (time.perf_counter() - t)

    def t_rare(cfg):
        t = time.perf_counter()
        s = run_rare(cfg, policy, None, progress=False).summary
        return s["runs"] / (time.perf_counter() - t)

    fns = {"sweep": t_sweep, "rare mc": lambda: t_rare(mc), "rare ce": lambda: t_rare(ce)}
    t0 = time.perf_counter()
    for f in fns.values():  # warm up: compile once (the same program for all three)
        f()
    warm = time.perf_counter() - t0
    rates = {k: [] for k in fns}
    for _ in range(args.repeats):
        for k, f in fns.items():
            rates[k].append(f())
    med = {k: float(np.median(v)) for k, v in rates.items()}
    load = os.getloadavg()[0]
    print(
        f"CPU: {_cpu()}, {os.cpu_count()} cores, {jax.device_count()} JAX device(s), "
        f"load average {load:.1f}; program: {label}, {n:,} runs, block {b}; warm-up "
        f"(compile) {warm:.0f} s; median of {args.repeats}"
    )
    print("| engine | runs/s | vs sweep |")
    print("|---|---|---|")
    for k, v in med.items():
        print(f"| {k} | {v:,.0f} | {v / med['sweep']:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
