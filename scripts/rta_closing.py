"""Closing starts (jaxsat.tasks.closing) under the RTA filters: the robust filter's
recoverable-start check (docs/rta.md, "Closing starts").

    python scripts/rta_closing.py --plant cw --gap 61 --runs 1 --rta pure default robust
    python scripts/rta_closing.py --plant sim --gap 64 --runs 16 --rta robust

Prints per task and filter the minimum over runs of the agent-agent and agent-chief
separations (between-tick envelope), the peak speed and the fewest targets reached
(400 s horizon; the waypoint lies beyond the other agent or the chief).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="cw")
    ap.add_argument("--gap", type=float, default=61.0, help="pair separation at the start, m")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--horizon", type=float, default=400.0)
    ap.add_argument("--rta", nargs="+", default=["robust"])
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.experiment import _run_batch, controller_for
    from jaxsat.loop import ClosedLoop, horizon_steps
    from jaxsat.plants.registry import make_plant
    from jaxsat.rta import RTAFilter
    from jaxsat.rta.presets import rta_params
    from jaxsat.tasks.closing import closing_tasks

    pol = jaxsat.load_policy()
    plant = make_plant(a.plant)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.runs)
    steps = horizon_steps(a.horizon, plant.dt)
    print(f"plant {a.plant}, gap {a.gap} m, {a.runs} run(s)\n")
    print("| task | filter | min agent-agent m | min agent-chief m | max speed m/s | targets |")
    print("|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    for preset in a.rta:
        rta = RTAFilter(rta_params(plant, preset))
        loop = ClosedLoop(plant, policy=pol, rta=rta, controller=controller_for(pol, plant))
        for name, task in closing_tasks(a.gap).items():
            s, _ = _run_batch(loop, task, keys, steps, False)
            s = {k: np.asarray(v) for k, v in s.items()}
            print(
                f"| {name} | {preset} | {s['min_separation_m'].min():.3f} | "
                f"{s['min_chief_distance_m'].min():.3f} | {s['max_speed'].max():.4f} | "
                f"{int(s['targets_reached'].min())} |",
                flush=True,
            )
    print(f"\n{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
