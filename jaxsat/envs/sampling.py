"""Cheap counter-based uniforms for per-episode resets inside a batched step.

Per-env threefry keys cost ~0.4 us per env and step on CPU, 10x the CW env step itself; the
fresh auto-reset needs 6 uniforms per env and step (computed for every env under vmap). This
hashes (seed, counter, index) with two rounds of the "lowbias32" integer finaliser (C. Wellons,
2018: bias 0.17 on the avalanche test), fully elementwise so XLA fuses it into the step.
Statistical use only (task sampling); keys for noise still come from jax.random.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["hash_uniform"]

_GOLDEN = 0x9E3779B9


def _lowbias32(x):
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def hash_uniform(seed, counter, num: int, dtype=jnp.float32):
    """Uniforms in [0, 1) -> (..., num) from uint32 seed (...) and counter (...)."""
    seed = jnp.asarray(seed, jnp.uint32)[..., None]
    counter = jnp.asarray(counter, jnp.uint32)[..., None]
    idx = jnp.arange(num, dtype=jnp.uint32)
    h = _lowbias32(seed ^ _lowbias32(counter * jnp.uint32(num) + idx + jnp.uint32(_GOLDEN)))
    h = _lowbias32(h + seed * jnp.uint32(_GOLDEN))
    return (h >> 8).astype(dtype) * jnp.asarray(2.0**-24, dtype)
