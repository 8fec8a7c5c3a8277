"""The batched chunk program: blocks of runs batched, blocks mapped, split over devices.

A run is the waypoint task on a ``ClosedLoop`` (plant, policy, filter, controller); a block is
one ``jaxsat.tasks.waypoints.run_runs`` batch (one while loop, the tick vmapped). The group's
per-run ``(plant, rta, task)`` leaves that vary are batched inputs, the constant ones are
passed once. Both are jit arguments (data): new values, the same program.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.experiment import METRICS
from jaxsat.loop import ClosedLoop
from jaxsat.sharding import shard_map_batch
from jaxsat.tasks.waypoints import run_runs


def _merge(treedef, mask, const, batched):
    it = iter(batched)
    leaves = [next(it) if m else c for m, c in zip(mask, const, strict=True)]
    return jax.tree.unflatten(treedef, leaves)


@dataclasses.dataclass(frozen=True)
class ChunkSpec:
    """The static part of a chunk program: the per-run (plant, rta, task) tree structure, which
    of its leaves are batched, the loop length and the device mesh (or None). The policy is
    data (an argument of the program): one program serves every policy of one network."""

    treedef: Any
    mask: tuple[bool, ...]
    num_steps: int
    mesh: Any = None


def _chunk_program_fn(spec: ChunkSpec, driver, const, keys, batched):
    """Blocks of runs: keys (NB, B, 2) and the varying leaves (NB, B, ...) -> summaries
    (NB, B). Blocks run one after another on each device (lax.map), the runs of a block
    together (``run_runs``); driver = (policy, controller), shared by every run; const holds
    the leaves shared by every run (None where batched)."""
    policy, controller = driver

    def blocks(keys, batched, const):
        def make(bl):
            plant, rta, task = _merge(spec.treedef, spec.mask, const, bl)
            return ClosedLoop(plant, policy=policy, rta=rta, controller=controller), task

        def block(b):
            s = run_runs(make, b[0], b[1], spec.num_steps)[0]
            return {k: s[k] for k in METRICS}

        return jax.lax.map(block, (keys, batched))

    if spec.mesh is not None:
        blocks = shard_map_batch(blocks, spec.mesh, n_batched=2, n_replicated=1)
    return blocks(keys, batched, const)


_chunk_program = jax.jit(_chunk_program_fn, static_argnames=("spec",))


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
