"""Linear assignment in pure JAX (jit / vmap): the shortest-augmenting-path Hungarian method.

    col = linear_assignment(cost)       # cost (n, m), n <= m  ->  col (n,) int32

The Jonker-Volgenant / Crouse shortest augmenting path algorithm (the one behind
``scipy.optimize.linear_sum_assignment``): one augmenting path per row, each a Dijkstra search
over the columns with reduced costs, then a dual update and the augmentation. Exact for finite
costs (use a large finite cost, not inf, for forbidden pairs). Work O(n^2 m); every loop is a
bounded ``lax`` loop, so it vmaps over batches of problems.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["linear_assignment", "assignment_cost"]


def _augmenting_path(cost, u, v, row4col, cur):
    """Dijkstra from row `cur` to the nearest free column -> (sink, path, shortest, SR, SC)."""
    n, m = cost.shape
    inf = jnp.asarray(jnp.inf, cost.dtype)

    def body(s):
        i, min_val, sink, path, shortest, SR, SC = s
        SR = SR.at[i].set(True)
        r = min_val + cost[i] - u[i] - v
        better = ~SC & (r < shortest)
        path = jnp.where(better, i, path).astype(jnp.int32)
        shortest = jnp.where(better, r, shortest)
        cand = jnp.where(SC, inf, shortest)
        lowest = cand.min()
        low = ~SC & (cand == lowest)
        free = low & (row4col < 0)
        j = jnp.where(free.any(), jnp.argmax(free), jnp.argmax(low)).astype(jnp.int32)
        SC = SC.at[j].set(True)
        sink = jnp.where(row4col[j] < 0, j, -1).astype(jnp.int32)
        return row4col[j], lowest, sink, path, shortest, SR, SC

    init = (
        jnp.asarray(cur, jnp.int32),
        jnp.zeros((), cost.dtype),
        jnp.asarray(-1, jnp.int32),
        -jnp.ones(m, jnp.int32),
        jnp.full(m, inf),
        jnp.zeros(n, bool),
        jnp.zeros(m, bool),
    )
    _, min_val, sink, path, shortest, SR, SC = jax.lax.while_loop(lambda s: s[2] < 0, body, init)
    return min_val, sink, path, shortest, SR, SC


def linear_assignment(cost: jax.Array) -> jax.Array:
    """Minimum-cost assignment of every row to a distinct column: cost (n, m), n <= m, finite
    -> col4row (n,) int32."""
    n, m = cost.shape
    if n > m:
        raise ValueError(
            f"linear_assignment: needs rows <= columns, got cost of shape {cost.shape}"
        )

    def row(cur, s):
        u, v, col4row, row4col = s
        min_val, sink, path, shortest, SR, SC = _augmenting_path(cost, u, v, row4col, cur)
        others = SR & (jnp.arange(n) != cur)
        u = u + jnp.where(others, min_val - shortest[jnp.maximum(col4row, 0)], 0.0)
        u = u.at[cur].add(min_val)
        v = v - jnp.where(SC, min_val - shortest, 0.0)

        def aug(a):
            j, col4row, row4col, _ = a
            i = path[j]
            row4col = row4col.at[j].set(i)
            nxt = col4row[i]
            col4row = col4row.at[i].set(j)
            return nxt, col4row, row4col, i == cur

        _, col4row, row4col, _ = jax.lax.while_loop(
            lambda a: ~a[3], aug, (sink, col4row, row4col, jnp.zeros((), bool))
        )
        return u, v, col4row, row4col

    s = (
        jnp.zeros(n, cost.dtype),
        jnp.zeros(m, cost.dtype),
        -jnp.ones(n, jnp.int32),
        -jnp.ones(m, jnp.int32),
    )
    return jax.lax.fori_loop(0, n, row, s)[2]


def assignment_cost(cost: jax.Array, col4row: jax.Array) -> jax.Array:
    """Total cost of an assignment col4row (n,) under cost (n, m)."""
    return cost[jnp.arange(cost.shape[0]), col4row].sum()
