"""Plant throughput: simulated agent-seconds per wall-clock second, CW vs J2 ("LINCS SIM").

    python benchmarks/plant_throughput.py [--batches 1 256 4096] [--agents-per-env 1]
                                          [--repeats 5] [--devices 2]

Each batch entry is one environment (its own chief) with ``--agents-per-env`` deputies; an
agent-second is one deputy simulated for one second. The batch is vmapped and, when it divides
evenly, sharded over ``--devices`` host CPU devices (XLA runs each on its own thread; one per
core). A call runs ``jit(scan(vmap(step)))`` over a fixed number of policy ticks (1 s each, J2
with its default 0.1 s RK4 substeps, float64); the table shows medians over repeats, after one
warm-up (compile) call. ``cpu/wall`` is the process CPU time over wall time (about the number
of cores actually obtained; below the device count on a shared machine) and ``per cpu-s`` the
agent-seconds per CPU-second, the load-independent cost of the step.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from jaxsat import compile_cache  # imports no jax


def _parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 256, 4096])
    ap.add_argument("--agents-per-env", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--devices", type=int, default=2, help="host CPU devices to shard over")
    ap.add_argument("--j2-ticks", type=int, default=20, help="policy ticks per timed call (J2)")
    ap.add_argument("--cw-ticks", type=int, default=500, help="policy ticks per timed call (CW)")
    compile_cache.add_option(ap)
    args = ap.parse_args()
    for name in ("agents_per_env", "repeats", "devices", "j2_ticks", "cw_ticks"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if min(args.batches) < 1:
        ap.error("--batches must all be >= 1")
    return args


def main():
    args = _parse()
    flag = f"--xla_force_host_platform_device_count={args.devices}"
    if "jax" not in sys.modules and flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()

    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from jaxsat.plants import CWPlant, J2Plant

    jax.config.update("jax_enable_x64", True)  # the J2 plant's ECI propagation is float64
    compile_cache.configure(enabled=not args.no_cache)

    devices = jax.devices()[: args.devices]
    mesh = Mesh(np.array(devices), ("b",))
    A = args.agents_per_env
    plants = [
        ("CW (exact ZOH)", CWPlant(), args.cw_ticks),
        ("J2 (RK4 0.1 s)", J2Plant(), args.j2_ticks),
    ]

    def measure(plant, B, ticks):
        rng = np.random.default_rng(0)
        rel = jnp.asarray(rng.uniform(-300, 300, (B, A, 6)) * np.array([1, 1, 1, 1e-3, 1e-3, 1e-3]))
        thrust = jnp.asarray(rng.uniform(-1, 1, (B, A, 3)))
        state = jax.vmap(plant.init)(rel)
        if B % len(devices) == 0 and len(devices) > 1:
            shard = NamedSharding(mesh, PartitionSpec("b"))
            state, thrust = jax.device_put((state, thrust), shard)

        @jax.jit
        def run(state, thrust):
            def body(s, _):
                return jax.vmap(plant.step)(s, thrust), None

            return jax.lax.scan(body, state, None, length=ticks)[0]

        jax.block_until_ready(run(state, thrust))
        walls, cpus = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(run(state, thrust))
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        agent_s = B * A * ticks * plant.dt
        return agent_s / float(np.median(walls)), float(np.median(cpus)) / float(np.median(walls))

    print(f"devices: {len(devices)} x {devices[0].platform}, agents per env: {A}, "
          f"repeats: {args.repeats} (medians), os.cpu_count() = {os.cpu_count()}")  # fmt: skip
    header = f"{'plant':<16} {'batch':>6} {'agent-s/s':>12} {'cpu/wall':>9} {'per cpu-s':>12}"
    print(header)
    print("-" * len(header))
    results = {}
    for name, plant, ticks in plants:
        for B in args.batches:
            rate, load = measure(plant, B, ticks)
            results[(name, B)] = rate
            print(f"{name:<16} {B:>6} {rate:>12.3e} {load:>9.2f} {rate / load:>12.3e}", flush=True)
    print()
    print("ratio CW / J2 (same batch): " + ", ".join(
        f"{B}: {results[(plants[0][0], B)] / results[(plants[1][0], B)]:.1f}x" for B in args.batches
    ))  # fmt: skip


if __name__ == "__main__":
    main()
