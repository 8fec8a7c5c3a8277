"""Simulated agent-seconds per second: CPS plant (emulated lab) next to the SIM plant, one run.

    python benchmarks/cps_throughput.py [--steps 100] [--repeats 5] [--sizes 1 64 512]
                                        [--lab-rate 100]

Each timed run is `steps` control periods (1 s) of N independent single-agent episodes under
a bounded feedback law (jit(scan(vmap(step))))), float64. Plants: the SIM plant (J2Plant:
two-body + J2, RK4 at 0.1 s) and the CPS plant wrapping that same J2Plant (default lab:
100 Hz lab substeps of quadrotor, capture, estimator, safety filter), plus the CPS plant over
the CW plant to separate the lab's own cost. Reported: median wall time over repeats after a
warm-up/compile run, agent-seconds per second and the ratio to SIM at the same N.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat import compile_cache  # noqa: E402  (imports no jax)
from jaxsat.plants import CPSPlant, CWPlant, J2Plant

GOAL = np.array([300.0, 0.0, 0.0])


def make_runner(plant, n_envs: int, steps: int):
    @jax.jit
    def run(keys):
        def episode(key):
            k0, k1 = jax.random.split(key)
            s = plant.init(jnp.array([[-200.0, 0.0, 0.0, 0.0, 0.0, 0.0]]), k0)

            def body(s, k):
                rel = plant.observe(s)
                u = jnp.clip(0.01 * (GOAL - rel[:, :3]) - 0.5 * rel[:, 3:], -1.0, 1.0)
                return plant.step(s, u, k), None

            s, _ = jax.lax.scan(body, s, jax.random.split(k1, steps))
            return plant.true_state(s).sum()  # the whole state: nothing is dead code

        return jax.vmap(episode)(keys)

    def go(seed):
        keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
        return jax.block_until_ready(run(keys))

    return go


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=100, help="control periods (1 s) per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 512])
    ap.add_argument("--lab-rate", type=float, default=100.0, help="CPS lab rate, Hz")
    compile_cache.add_option(ap)
    a = ap.parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    jax.config.update("jax_enable_x64", True)  # the J2 plant's ECI propagation is float64

    sim = J2Plant()
    plants = {
        "SIM (J2Plant)": sim,
        "CPS (J2 inner)": CPSPlant(inner=sim, lab_rate=a.lab_rate),
        "CPS (CW inner)": CPSPlant(inner=CWPlant(), lab_rate=a.lab_rate),
    }
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform}, {a.steps} steps x 1 s, "
        f"lab rate {a.lab_rate:g} Hz, median of {a.repeats}"
    )
    print(f"{'plant':<16} {'N':>6} {'median s':>10} {'agent-s/s':>12} {'vs SIM':>8}")
    for n in a.sizes:
        base = None
        for name, plant in plants.items():
            go = make_runner(plant, n, a.steps)
            go(0)  # compile + warm-up
            times = []
            for r in range(a.repeats):
                t = time.perf_counter()
                go(r + 1)
                times.append(time.perf_counter() - t)
            med = statistics.median(times)
            rate = n * a.steps * plant.dt / med
            base = rate if base is None else base
            print(f"{name:<16} {n:>6} {med:>10.4f} {rate:>12.4g} {rate / base:>8.3f}")


if __name__ == "__main__":
    main()
