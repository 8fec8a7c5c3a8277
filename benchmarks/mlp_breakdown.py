"""Where the time of the MLP-policy env benchmark goes: the 64x64 policy network piece by piece.

    python benchmarks/mlp_breakdown.py [--envs 4096] [--steps 500] [--repeats 7]

Each row is T steps of a closed loop over N states split across every host device (the same
layout as ``env_throughput.py``): a (N, 6) state goes through the piece and feeds back, so
nothing is hoisted out of the loop. Rows: the 6-64-64-3 MLP with tanh (the benchmark's
policy), with swish (the shipped policy's activation, brax's default) and with ReLU; the MLP
without activations; the 64x64 hidden matmul alone; the env step with random actions. Printed:
median steps/s over repeats (after a warm-up/compile run) and ns per step, so the pieces can be
added up against the 200 ns per step that 5M env steps/s allows. ``--peak`` adds the matmul's
rate in multiply-adds per second per core.
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from env_throughput import make_jax_runner, median_rate, mlp_params  # noqa: E402

HIDDEN_MACS = 64 * 64  # multiply-adds of the hidden layer per step
MLP_MACS = 6 * 64 + 64 * 64 + 64 * 3


def pieces():
    """name -> f(x (B, 6)) -> (B, 3): the network and its parts, random float32 weights."""
    (w1, b1), (w2, b2), (w3, b3) = mlp_params(jax.random.PRNGKey(1))
    tile = lambda x: jnp.tile(x, (1, 11))[:, :64]  # noqa: E731  (B, 6) -> (B, 64), ~free

    def mlp(act):
        return lambda x: jnp.tanh(act(act(x @ w1 + b1) @ w2 + b2) @ w3 + b3)

    return {
        "MLP tanh (benchmark policy)": mlp(jnp.tanh),
        "MLP swish (shipped activation)": mlp(jax.nn.swish),
        "MLP relu": mlp(jax.nn.relu),
        "MLP, no activations": lambda x: ((x @ w1 + b1) @ w2 + b2) @ w3 + b3,
        "64x64 hidden matmul alone": lambda x: (tile(x) @ w2)[:, :3],
    }


def closed_loop_runner(f, n: int, steps: int):
    ndev = jax.device_count() if n % jax.device_count() == 0 else 1
    sharding = NamedSharding(Mesh(jax.devices()[:ndev], ("batch",)), PartitionSpec("batch"))
    mix = jnp.asarray(np.random.default_rng(0).normal(size=(3, 6)).astype(np.float32))

    @jax.jit
    def run(x):
        def body(x, _):
            return x + 0.01 * (f(x) @ mix), None

        return jax.lax.scan(body, x, None, length=steps)[0].sum()

    def go(seed):
        x0 = jax.random.normal(jax.random.PRNGKey(seed), (n, 6), jnp.float32)
        return jax.block_until_ready(run(jax.device_put(x0, sharding)))

    return go


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--envs", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--peak", action="store_true", help="print the matmul's MAC/s per core")
    compile_cache.add_option(ap)
    a = ap.parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    for name, v in (("--envs", a.envs), ("--steps", a.steps), ("--repeats", a.repeats)):
        if v < 1:
            ap.error(f"{name} must be >= 1, got {v}")
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform} x{jax.device_count()}, "
        f"{os.cpu_count()} CPUs; N={a.envs}, {a.steps} steps, median of {a.repeats}"
    )
    print(f"{'piece':<34} | {'steps/s':>12} | {'ns/step':>8}")
    print("-" * 60)
    rates = {}
    for name, f in pieces().items():
        rates[name] = median_rate(
            closed_loop_runner(f, a.envs, a.steps), a.envs, a.steps, a.repeats
        )
    rates["env step, random actions"] = median_rate(
        make_jax_runner(a.envs, a.steps, "random"), a.envs, a.steps, a.repeats
    )
    for name, r in rates.items():
        print(f"{name:<34} | {r:12,.0f} | {1e9 / r:8.1f}")
    tanh, env = rates["MLP tanh (benchmark policy)"], rates["env step, random actions"]
    print(
        f"sum, MLP tanh + env step: {1e9 / tanh + 1e9 / env:.1f} ns/step "
        f"({1 / (1 / tanh + 1 / env):,.0f} steps/s); 5M steps/s needs <= 200 ns"
    )
    if a.peak:
        mm = rates["64x64 hidden matmul alone"]
        per_core = mm * HIDDEN_MACS / os.cpu_count()
        print(
            f"hidden matmul: {per_core / 1e9:.1f} G multiply-adds/s per core; the whole MLP is "
            f"{MLP_MACS} multiply-adds per step ({5e6 * MLP_MACS / 1e9:.1f} G/s at 5M steps/s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
