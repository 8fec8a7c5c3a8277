"""What the robust filter's CW model does not see on the CPS plant: the per-tick state jump the
emulated lab feeds back, alone and per lab effect (docs/rta.md, "CPS disturbance bound").

    python scripts/cps_disturbance.py [--ticks 600] [--runs 8]

One emulated deputy flies random held thrust (each axis U(-1, 1) N, redrawn every tick, speed
kept below 3 m/s by braking above it) around (150, 0, 0) m on the CPS plant with the SIM timing.
Every tick the fed-back state is compared with the inner plant's own end state from the same
start and thrust (what the filter's model predicts, up to the CW-vs-J2 error): the velocity
jump dv (m/s) and position jump dp (m), as an equivalent acceleration dv / T over the tick.
Configurations: every effect on (the preset), each effect alone on an ideal lab (PD tracking
only), and none.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

CONFIGS = {
    "all (preset)": {},
    "none (PD only)": {"gust": 0, "mocap": 0, "lag": 0, "latency": 0},
    "latency (0.1 s action)": {"gust": 0, "mocap": 0, "lag": 0},
    "mocap noise + latency": {"gust": 0, "lag": 0, "latency": 0},
    "tracking lag": {"gust": 0, "mocap": 0, "latency": 0},
    "gusts": {"mocap": 0, "lag": 0, "latency": 0},
}


def ablated(plant, off: dict):
    """The CPS plant with the named effects switched off (see ``CONFIGS``)."""
    from jaxsat.params import replace

    for k in off:
        if k == "gust":
            plant = replace(replace(plant, "gust.sigma_h", 0.0), "gust.sigma_v", 0.0)
        elif k == "mocap":
            plant = replace(replace(plant, "mocap.noise_std", 0.0), "mocap.latency", 0.0)
        elif k == "lag":
            plant = replace(plant, "quad.thrust_lag", 0.0)
        elif k == "latency":
            plant = replace(replace(plant, "inner.timing.latency", 0.0), "inner.timing.jitter", 0.0)
    return plant


def jumps(plant, ticks: int, runs: int, seed: int = 0):
    """-> (dv (runs, ticks) m/s, dp (runs, ticks) m, T (runs, ticks) s) per tick."""

    def one(key):
        rel0 = jnp.array([[150.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
        k0, key = jax.random.split(key)
        st = plant.init(rel0, k0)

        def tick(st, key):
            k_u, k_step = jax.random.split(key)
            meas = plant.observe(st)
            u = jax.random.uniform(k_u, (1, 3), minval=-1.0, maxval=1.0)
            fast = jnp.linalg.norm(meas[:, 3:], axis=-1, keepdims=True) > 2.5
            u = jnp.where(fast, jnp.clip(-meas[:, 3:], -1.0, 1.0), u)
            new = plant.step(st, u, k_step)
            k_inner, _ = jax.random.split(k_step)
            ref = plant.inner.true_state(plant.inner.step(st.inner, u, k_inner))
            got = plant.true_state(new)
            T = plant.elapsed(new) - plant.elapsed(st)
            dv = jnp.linalg.norm(got[0, 3:] - ref[0, 3:])
            dp = jnp.linalg.norm(got[0, :3] - ref[0, :3])
            return new, (dv, dp, T)

        return jax.lax.scan(tick, st, jax.random.split(key, ticks))[1]

    keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    return [np.asarray(x) for x in jax.jit(jax.vmap(one))(keys)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600)
    ap.add_argument("--runs", type=int, default=8)
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    from jaxsat.plants.registry import make_plant

    base = make_plant("cps", emulated=(True,))
    print(f"{a.runs} runs x {a.ticks} ticks (first 20 dropped), one emulated deputy\n")
    print("| lab effects | dv mean m/s | dv p99.9 | dv max | dv max / T m/s^2 | dp p99.9 m |")
    print("|---|---|---|---|---|---|")
    for name, off in CONFIGS.items():
        dv, dp, T = (x[:, 20:] for x in jumps(ablated(base, off), a.ticks, a.runs))
        print(
            f"| {name} | {dv.mean():.4f} | {np.quantile(dv, 0.999):.4f} | {dv.max():.4f} | "
            f"{(dv / T).max():.4f} | {np.quantile(dp, 0.999):.4f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
