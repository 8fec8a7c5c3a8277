"""Robust RTA filter throughput beside the default's and the paper's, measured side by side.

    python benchmarks/rta_robust.py [--batch 8192] [--repeats 7]

Each filter (RTAParams.pure(), RTAParams(), RTAParams.robust()) runs on the same random
two-deputy states (positions +-300 m, velocities +-4 m/s, measured accelerations +-0.5 m/s^2,
nominal and held thrust +-1 N), ``jit(vmap)`` over the batch split across the host devices;
the timed calls alternate between the filters (round-robin, median per filter) so that load
on a shared machine hits them alike. One "solve" is the whole filter for one deputy; QPs per
solve: pure 1, default 2 (discrete-speed pass), robust ``speed_passes`` (3). Prints a Markdown
table and the CPU model.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jax  # noqa: E402
import numpy as np  # noqa: E402


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        return "unknown"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=8192)
    ap.add_argument("--repeats", type=int, default=7)
    compile_cache.add_option(ap)
    a = ap.parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    jax.config.update("jax_enable_x64", True)
    from jaxsat.constants import N_DEFAULT
    from jaxsat.rta import RTAFilter, RTAParams
    from jaxsat.sharding import batch_mesh, shard_batch

    mesh = batch_mesh()
    n = -(-a.batch // mesh.size) * mesh.size
    A = 2
    rng = np.random.default_rng(0)
    rel = np.concatenate([rng.uniform(-300, 300, (n, A, 3)), rng.uniform(-4, 4, (n, A, 3))], -1)
    acc = rng.uniform(-0.5, 0.5, (n, A, 3))
    nom = rng.uniform(-1, 1, (n, A, 3))
    held = rng.uniform(-1, 1, (n, A, 3))
    args = [shard_batch(x, mesh) for x in (rel, acc, nom, held)]
    filters = {
        "pure (paper)": (RTAParams.pure(), 1),
        "default": (RTAParams(), 2),
        "robust": (RTAParams.robust(), RTAParams.robust().speed_passes),
    }
    fns = {}
    for name, (p, _) in filters.items():
        filt = RTAFilter(p)
        fns[name] = jax.jit(jax.vmap(lambda r, c, u, h, f=filt: f(r, c, u, N_DEFAULT, held=h)[0]))
        jax.block_until_ready(fns[name](*args))  # compile
    times = {k: [] for k in fns}
    for _ in range(a.repeats):
        for name, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            times[name].append(time.perf_counter() - t0)
    load = os.getloadavg()[0]
    print(f"CPU: {cpu_model()}; {os.cpu_count()} cores; {mesh.size} host devices; load {load:.1f}")
    print(f"{n} two-deputy calls per timed run, median of {a.repeats}, round-robin\n")
    print("| filter | deputy solves/s | QPs per solve | QPs/s | vs default |")
    print("|---|---|---|---|---|")
    base = n * A / statistics.median(times["default"])
    for name, (_, q) in filters.items():
        rate = n * A / statistics.median(times[name])
        print(f"| {name} | {rate:,.0f} | {q} | {rate * q:,.0f} | {rate / base:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
