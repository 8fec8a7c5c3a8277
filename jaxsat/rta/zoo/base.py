"""What every zoo filter shares: the info record, batching over leading axes, input checks.

A zoo filter is a frozen (hashable) dataclass; ``filt(state (..., d), u_des (..., dim),
step_size) -> (u (..., dim) N, ZooInfo)`` flattens the leading axes (runs, agents, steps), runs
its one-state rule ``_one`` under jax.vmap, and restores them. ``step_size`` is static (a
Python number of seconds: the backup-trajectory kinds take int(window / step_size) steps, as the
peer does). The call is jitted per (filter, step_size) and is itself jit/vmap/grad-able.
Computes in float64 (needs ``jax_enable_x64``).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.params import require_x64

__all__ = ["ZooFilterBase", "ZooInfo", "binding_fractions", "check_step_size"]


@struct.dataclass
class ZooInfo:
    """Per-state diagnostics (leading axes of the state; C = len(filt.names)).

    active (...) bool: the filter intervened (the peer's ``intervening``: Simplex switched to the
    backup; ASIF |u_qp - u_des| > epsilon); intervention (...) N: |u - u_des|;
    binding (..., C) bool: attribution per name of ``filt.names`` -- ASIF: the constraint's row
    (any of its rows along a backup trajectory) or the actuator box is in the QP's active set
    at the solution; Simplex: the constraint is violated on the checked prediction and so
    triggered the switch; values (..., K) the constraints' h at the current state (K
    constraints); violation (...) : ASIF, the largest violation of a hard row or of the box at
    the QP solution (> 0 only where the hard QP has no solution); Simplex 0.
    """

    active: jax.Array
    intervention: jax.Array
    binding: jax.Array
    values: jax.Array
    violation: jax.Array


def binding_fractions(info: ZooInfo, names: tuple[str, ...]) -> dict[str, jax.Array]:
    """``rta_binding_<name>``: the fraction of states in which each name bound -> {name: ()}."""
    b = info.binding.reshape(-1, len(names)).astype(jnp.float64)
    return {f"rta_binding_{k}": jnp.mean(b[:, i]) for i, k in enumerate(names)}


def check_step_size(v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"step_size must be a Python number of seconds > 0, got {v!r}")
    return float(v)


@functools.partial(jax.jit, static_argnums=(0, 3))
def _apply(filt, state, u_des, dt):
    """vmap of the one-state rule; in chunks of ``filt.chunk`` states (a scan over vmapped
    chunks) where the filter sets one: the QP's early-exit loop then runs, per chunk, only as
    long as that chunk's slowest state needs, not the whole batch's."""
    chunk = getattr(filt, "chunk", 0)
    if chunk and state.shape[0] > chunk:
        return jax.lax.map(lambda a: filt._one(a[0], a[1], dt), (state, u_des), batch_size=chunk)
    return jax.vmap(filt._one, in_axes=(0, 0, None))(state, u_des, dt)


class ZooFilterBase:
    """Mixin of the zoo's filters: ``__call__`` over (..., d) states; subclasses define
    ``system`` (CWHSystem), ``names`` and ``_one(state (d,), u_des (dim,), dt) -> (u, ZooInfo)``."""

    def __call__(self, state, u_des, step_size):
        require_x64(type(self).__name__)
        dt = check_step_size(step_size)
        d, k = self.system.state_dim, self.system.dim
        state = jnp.asarray(state, jnp.float64)
        u_des = jnp.asarray(u_des, jnp.float64)
        if state.shape[-1:] != (d,) or u_des.shape[-1:] != (k,):
            raise ValueError(
                f"{type(self).__name__}: state must be (..., {d}) and u_des (..., {k}), got "
                f"{state.shape} and {u_des.shape}"
            )
        lead = jnp.broadcast_shapes(state.shape[:-1], u_des.shape[:-1])
        s = jnp.broadcast_to(state, (*lead, d)).reshape(-1, d)
        u = jnp.broadcast_to(u_des, (*lead, k)).reshape(-1, k)
        out, info = _apply(self, s, u, dt)
        return out.reshape(*lead, k), jax.tree.map(lambda a: a.reshape(*lead, *a.shape[1:]), info)
