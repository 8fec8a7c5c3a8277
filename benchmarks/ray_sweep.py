"""Sweep throughput on this process vs a local Ray runtime, same design, side by side.

    python benchmarks/ray_sweep.py [--runs 512] [--chunk 128] [--workers 2] [--repeats 3]

Design: Exp 1 on the SIM plant (the registry preset: J2, RK4 0.1 s substeps, LINCS timing)
with the shipped policy, `--runs` replicates, `--chunk` runs per chunk (one Ray task each).
Local: this process, the blocks split over XLA host devices (one per core). Ray: a local
runtime with `--workers` worker processes (one device each). Each configuration runs once to
compile (reported as "cold"), then `--repeats` times warm (median reported). Per-task overhead:
the same with one-run chunks of the cheap CW plant, (Ray wall - local wall) / tasks.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402


def _design(runs: int, chunk: int, plant: str, name: str):
    from jaxsat.sweep import SweepDesign

    block = min(chunk, 512)
    return SweepDesign.from_dict(
        {
            "name": name,
            "scenario": "exp1",
            "replicates": runs,
            "chunk": chunk,
            "block": block,
            "factors": {"plant": [plant]},
        }
    )


def _time(design, policy, executor, repeats):
    from jaxsat.sweep import run_sweep

    t0 = time.perf_counter()
    run_sweep(design, policy, progress=False, executor=executor)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_sweep(design, policy, progress=False, executor=executor)
        warm.append(time.perf_counter() - t0)
    return cold, statistics.median(warm)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=512, help="runs of the throughput design")
    ap.add_argument("--chunk", type=int, default=128, help="runs per chunk (per Ray task)")
    ap.add_argument("--workers", type=int, default=2, help="Ray worker processes")
    ap.add_argument("--repeats", type=int, default=3, help="warm repeats (median)")
    ap.add_argument("--tasks", type=int, default=32, help="one-run CW chunks for the overhead")
    compile_cache.add_option(ap)
    a = ap.parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.sweep.ray_exec import RayExecutor

    policy = jaxsat.load_policy()
    cpu = next(
        (ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if "model name" in ln), "?"
    )
    print(f"CPU: {cpu}, {os.cpu_count()} cores, {jax.device_count()} XLA host devices")
    big = _design(a.runs, a.chunk, "sim", "ray-bench")
    small = _design(a.tasks, 1, "cw", "ray-overhead")
    loc = {"sim": _time(big, policy, None, a.repeats), "cw": _time(small, policy, None, a.repeats)}
    with RayExecutor(workers=a.workers) as ex:
        ray_ = {
            "sim": _time(big, policy, ex, a.repeats),
            "cw": _time(small, policy, ex, a.repeats),
        }
    print(f"\nExp 1 SIM, {a.runs} runs in chunks of {a.chunk}:")
    print(f"{'':>22} {'cold s':>8} {'warm s':>8} {'runs/min warm':>14}")
    for name, (cold, warm) in (("local", loc["sim"]), (f"ray, {a.workers} workers", ray_["sim"])):
        print(f"{name:>22} {cold:8.1f} {warm:8.2f} {60 * a.runs / warm:14,.0f}")
    print(f"ray / local runs/min (warm): {loc['sim'][1] / ray_['sim'][1]:.2f}")
    over = (ray_["cw"][1] - loc["cw"][1]) / a.tasks
    print(
        f"\nper-task overhead ({a.tasks} one-run CW chunks, warm): local {loc['cw'][1]:.2f} s, "
        f"ray {ray_['cw'][1]:.2f} s -> {1e3 * over:.1f} ms per task"
    )


if __name__ == "__main__":
    main()
