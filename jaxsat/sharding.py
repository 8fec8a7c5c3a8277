"""Batch-axis sharding: split a batch of independent runs over every device JAX sees.

    mesh = batch_mesh()                       # 1-D mesh over jax.devices(), axis "batch"
    f = shard_map_batch(jax.vmap(run), mesh)  # each device runs its own slice of the batch
    out = f(shard_batch(keys, mesh))

Runs are independent, so each device executes its slice with no communication (``shard_map``):
a ``while_loop`` over policy ticks stops on each device as soon as that device's runs are done.
The leading (batch) axis must be a multiple of the mesh size; ``pad_batch`` pads it by repeating
the last element. On one machine the mesh holds its local devices (CPU: set
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before importing jax to split the cores
into N devices). For more than one machine, run sweeps on Ray (``evaluate.py sweep --ray``,
docs/sweeps.md): each worker computes whole chunks on its own devices.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = [
    "BATCH_AXIS",
    "batch_mesh",
    "batch_sharding",
    "padded_size",
    "pad_batch",
    "shard_batch",
    "shard_map_batch",
    "to_host",
]

BATCH_AXIS = "batch"


def batch_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """1-D device mesh, axis ``"batch"``, over ``devices`` (default: all of jax.devices())."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("batch_mesh: devices must hold at least one device")
    return Mesh(np.array(devs), (BATCH_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Sharding that splits an array's leading axis over the mesh's batch axis."""
    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def padded_size(n: int, mesh: Mesh | None) -> int:
    """n rounded up to a multiple of the mesh size (n itself without a mesh)."""
    if n < 1:
        raise ValueError(f"padded_size: n must be >= 1, got {n}")
    k = 1 if mesh is None else mesh.size
    return -(-n // k) * k


def pad_batch(tree, size: int):
    """Pad every leaf's leading axis to ``size`` by repeating its last element (numpy or jax)."""

    def pad(x):
        n = x.shape[0]
        if n > size:
            raise ValueError(f"pad_batch: batch of {n} is larger than size {size}")
        if n == size:
            return x
        xp = np if isinstance(x, np.ndarray) else jax.numpy
        reps = xp.repeat(x[-1:], size - n, axis=0)
        return xp.concatenate([x, reps], axis=0)

    return jax.tree.map(pad, tree)


def shard_batch(tree, mesh: Mesh):
    """Place each leaf with its leading axis split over the mesh (global arrays on many hosts).

    Every process must pass the same full host values (e.g. keys derived from one seed).
    """
    sh = batch_sharding(mesh)

    def put(x):
        x = np.asarray(x)
        if x.shape[0] % mesh.size:
            raise ValueError(
                f"shard_batch: leading axis {x.shape[0]} is not a multiple of the "
                f"{mesh.size} devices of the mesh (pad it with pad_batch)"
            )
        if jax.process_count() == 1:
            return jax.device_put(x, sh)
        return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])

    return jax.tree.map(put, tree)


def shard_map_batch(fn: Callable, mesh: Mesh, n_batched: int = 1, n_replicated: int = 0):
    """fn(*batched, *replicated) -> batched outputs, run per device on its slice of the batch.

    The first ``n_batched`` arguments are split along their leading axis; the next
    ``n_replicated`` are given whole to every device; every output leaf is batched.
    """
    spec = PartitionSpec(BATCH_AXIS)
    in_specs = (spec,) * n_batched + (PartitionSpec(),) * n_replicated
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=spec, check_vma=False)


def to_host(tree):
    """Leaves as numpy arrays on the host (gathered from every process under multi-host)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return jax.tree.map(
            lambda x: np.asarray(multihost_utils.process_allgather(x, tiled=True)), tree
        )
    return jax.tree.map(np.asarray, tree)
