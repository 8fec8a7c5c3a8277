"""The batched chunk program: blocks of runs vmapped, blocks mapped, split over devices."""

from __future__ import annotations

import copy
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.experiment import METRICS, scenario_program
from jaxsat.sweep.design import FACTORS


def _bind_rta(rta, names, values):
    """A copy of the filter whose RTAParams fields `names` hold the traced `values`.

    Values were validated on the host (``plan``); the copy bypasses __post_init__ because the
    fields are tracers here. Only fields used arithmetically by the filter are bound.
    """
    if rta is None or not names:
        return rta
    p = copy.copy(rta.params)
    for i, k in enumerate(names):
        object.__setattr__(p, FACTORS[k].attr, values[i])
    f = copy.copy(rta)
    object.__setattr__(f, "params", p)
    return f


@functools.partial(
    jax.jit,
    static_argnames=("plant", "policy", "rta", "config", "num_steps", "n_wp", "rta_names", "mesh"),
)
def _chunk_program(
    plant, policy, rta, config, num_steps, n_wp, rta_names, mesh, keys, start, wps, acc, rv, tmo
):
    """Blocks of runs: keys (NB, B, 2), start (NB, B, A, 3), wps (NB, B, A, W, 3), acc (NB, B),
    rv (NB, B, len(rta_names)), tmo () -> summaries (NB, B, ...). Blocks run one after another
    on each device (lax.map), runs within a block in a vmap."""

    def one(key, start, wps, acc, rv, tmo):
        r = _bind_rta(rta, rta_names, rv)
        run = scenario_program(
            plant, policy, r, config, num_steps, False, n_wp, start, wps, tmo, acc
        )
        s = run(key)[0]
        return {k: s[k] for k in METRICS}

    def blocks(keys, start, wps, acc, rv, tmo):
        block = jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None))
        return jax.lax.map(lambda b: block(*b, tmo), (keys, start, wps, acc, rv))

    if mesh is not None:
        from jaxsat.sharding import shard_map_batch

        blocks = shard_map_batch(blocks, mesh, n_batched=5, n_replicated=1)
    return blocks(keys, start, wps, acc, rv, tmo)


@jax.jit
def _run_keys(seed, run_ids):
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(run_ids)


def run_keys(seed: int, run_ids) -> np.ndarray:
    """Per-run PRNG keys fold_in(PRNGKey(seed), run_id) -> (R, 2) uint32."""
    return np.asarray(_run_keys(jnp.uint32(seed), jnp.asarray(run_ids, jnp.uint32)))


def _layout(n: int, block: int, chunk: int, ndev: int) -> tuple[int, int, int]:
    """(block size, blocks per chunk, number of chunks) for a group of n runs.

    The block size depends only on the design and the group (never on the devices), so each
    run is computed by the same per-block program everywhere. Blocks per chunk: a multiple of
    the device count, at most ~chunk runs, choosing the fewest padded blocks (then the largest).
    """
    b = min(block, -(-n // 8) * 8)  # never larger than the group (rounded up to 8)
    nblocks = -(-n // b)
    kmax = max(1, -(-chunk // (b * ndev)))
    best = None
    for k in range(1, kmax + 1):
        per_chunk = k * ndev
        n_chunks = -(-nblocks // per_chunk)
        cost = (n_chunks * per_chunk, -per_chunk)
        if best is None or cost < best[0]:
            best = (cost, per_chunk, n_chunks)
    return b, best[1], best[2]
