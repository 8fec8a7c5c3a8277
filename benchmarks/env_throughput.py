"""Env steps per second: jaxsat WaypointEnv (jit(scan(vmap(step)))) vs a numpy-vectorized step.

    python benchmarks/env_throughput.py [--steps 500] [--repeats 5] [--sizes 1 1024 4096 16384]

Each timed run is T steps of N envs with auto-reset to fresh episodes, in float32. Policies:
uniform random actions and a 64x64 tanh MLP (random weights). The numpy baseline implements
the same step (CW ZOH matmul, SPEC reward, termination, fresh reset) on arrays of N envs.
Reported: median env steps/s over repeats (after one warm-up/compile run) and ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

from jaxsat.dynamics import cw_discretize  # noqa: E402
from jaxsat.envs import WaypointEnv, WaypointParams, wrap_for_training  # noqa: E402
from jaxsat.envs.sampling import hash_uniform  # noqa: E402


def mlp_params(key, sizes=(6, 64, 64, 3)):
    ps = []
    for k, (a, b) in zip(
        jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:]), strict=True
    ):
        ps.append(
            (jax.random.normal(k, (a, b), jnp.float32) / np.sqrt(a), jnp.zeros(b, jnp.float32))
        )
    return ps


def mlp_apply(ps, x):
    for i, (w, b) in enumerate(ps):
        x = x @ w + b
        if i < len(ps) - 1:
            x = jnp.tanh(x)
    return jnp.tanh(x)


def make_jax_runner(n_envs: int, steps: int, policy: str):
    env = wrap_for_training(WaypointEnv(), episode_length=WaypointParams().max_steps)
    params = mlp_params(jax.random.PRNGKey(1))

    # The batch axis is split over every device (2 forced host devices on a 2-core CPU).
    ndev = jax.device_count() if n_envs % jax.device_count() == 0 else 1
    sharding = NamedSharding(Mesh(jax.devices()[:ndev], ("batch",)), PartitionSpec("batch"))
    ids = jnp.arange(n_envs, dtype=jnp.uint32)

    @jax.jit
    def run(keys):
        s = env.reset(keys)

        def body(carry, _):
            s, t = carry
            if policy == "random":  # counter-hashed uniforms: jax.random per step costs more
                a = 2.0 * hash_uniform(ids + keys[:, 0], t, 3) - 1.0  # than the env step itself
            else:
                a = mlp_apply(params, s.obs)
            s = env.step(s, a)
            return (s, t + jnp.uint32(1)), s.reward.sum()

        _, r = jax.lax.scan(body, (s, jnp.uint32(0)), None, length=steps)
        return r.sum()

    def go(seed):
        keys = jax.device_put(jax.random.split(jax.random.PRNGKey(seed), n_envs), sharding)
        return jax.block_until_ready(run(keys))

    return go


class NumpyWaypointEnv:
    """The same step as WaypointEnv + fresh auto-reset, vectorized over N envs in numpy."""

    def __init__(self, n_envs: int, p: WaypointParams = WaypointParams(), seed: int = 0):
        self.p, self.n = p, n_envs
        Phi, Gamma = cw_discretize(p.n, p.dt, p.mass)
        self.PhiT, self.GammaT = Phi.T.astype(np.float32), Gamma.T.astype(np.float32)
        self.rng = np.random.default_rng(seed)
        self.scale = np.asarray(p.start_scale, np.float32)
        self.x = np.zeros((n_envs, 6), np.float32)
        self.goal = np.zeros((n_envs, 3), np.float32)
        self.t = np.zeros(n_envs, np.float32)
        self._reset(np.ones(n_envs, bool))

    def _reset(self, mask):
        k = int(mask.sum())
        if k:
            w = self.p.sample_half_width
            xy = self.rng.uniform(-w, w, (2, k, 3)).astype(np.float32) * self.scale
            self.x[mask] = np.concatenate([xy[0], np.zeros((k, 3), np.float32)], 1)
            self.goal[mask] = xy[1]
            self.t[mask] = 0

    def obs(self):
        return np.concatenate(
            [(self.x[:, :3] - self.goal) / self.p.obs_position_scale, self.x[:, 3:]], 1
        )

    def step(self, action):
        p = self.p
        u = np.clip(action, -1, 1) * p.f_c
        prev = self.x
        self.x = prev @ self.PhiT + u @ self.GammaT
        self.t += p.dt
        e_prev = np.linalg.norm(prev[:, :3] - self.goal, axis=1)
        e = np.linalg.norm(self.x[:, :3] - self.goal, axis=1)
        v = self.x[:, 3:]
        fast = np.linalg.norm(v, axis=1) > p.eta * p.sigma * e
        success = e < p.success_radius
        reward = p.alpha / (e + 1) + p.beta * (e_prev - e) - p.nu * np.abs(v).sum(1) * fast
        reward = reward + p.success_bonus * success - p.step_cost
        oob = np.any(np.abs(self.x[:, :3]) > p.position_bound, axis=1)
        done = success | oob | (self.t >= p.max_time)
        self._reset(done)
        return self.obs(), reward, done


def make_numpy_runner(n_envs: int, steps: int, policy: str):
    rng = np.random.default_rng(2)
    ws = [(np.asarray(w), np.asarray(b)) for w, b in mlp_params(jax.random.PRNGKey(1))]

    def run(seed):
        env = NumpyWaypointEnv(n_envs, seed=seed)
        obs, total = env.obs(), 0.0
        for _ in range(steps):
            if policy == "random":
                a = rng.uniform(-1, 1, (n_envs, 3)).astype(np.float32)
            else:
                h = obs
                for w, b in ws:
                    h = np.tanh(h @ w + b)
                a = h
            obs, r, _ = env.step(a)
            total += float(r.sum())
        return total

    return run


def median_rate(fn, n_envs, steps, repeats):
    fn(0)  # compile / warm-up
    ts = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(i + 1)
        ts.append(time.perf_counter() - t0)
    return n_envs * steps / statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 1024, 4096, 16384])
    ap.add_argument("--numpy-max-envs", type=int, default=16384)
    compile_cache.add_option(ap)
    args = ap.parse_args(argv)
    compile_cache.configure(enabled=not args.no_cache)
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform} x{jax.device_count()}, "
        f"{os.cpu_count()} CPUs; {args.steps} steps, median of {args.repeats}"
    )
    hdr = (
        f"{'N':>6} | {'policy':>7} | {'jaxsat steps/s':>15} | {'numpy steps/s':>14} | {'ratio':>7}"
    )
    print(hdr)
    print("-" * len(hdr))
    for n in args.sizes:
        for pol in ("random", "mlp"):
            r_jax = median_rate(make_jax_runner(n, args.steps, pol), n, args.steps, args.repeats)
            if n <= args.numpy_max_envs:
                r_np = median_rate(
                    make_numpy_runner(n, args.steps, pol), n, args.steps, args.repeats
                )
                ratio = f"{r_jax / r_np:7.1f}"
                r_np_s = f"{r_np:14,.0f}"
            else:
                r_np_s, ratio = f"{'-':>14}", f"{'-':>7}"
            print(f"{n:>6} | {pol:>7} | {r_jax:15,.0f} | {r_np_s} | {ratio}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
