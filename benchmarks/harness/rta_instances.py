"""Random RTA QP instances for validation and benchmarks (SPEC section 5 ranges).

Each instance is one deputy's constraint set: 1-3 neighbouring deputies plus the chief,
separations 30-400 m (own-chief and own-neighbour), speeds 0-8 m/s, neighbour and own measured
accelerations up to a_c, nominal thrust uniform in [-1.5, 1.5]^3 N (partly outside the box),
gamma3 log-uniform in [1e2, 1e8]. Separations below r_c with fast approach make many of them
hard-infeasible (no thrust in the box satisfies every row).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.constants import N_DEFAULT
from jaxsat.rta.barriers import RTAParams, rta_rows

__all__ = ["hard_infeasible", "quadprog_reference", "random_instances"]

MAX_NEIGHBOURS = 3


def _unit(rng, m):
    v = rng.normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_instances(N: int, seed: int = 0, params: RTAParams | None = None, n=N_DEFAULT):
    """N random instances -> dict of float64 numpy arrays.

    Keys: own (N,6), others (N,4,6) [chief first, then 3 neighbour slots], others_acc (N,4,3),
    own_acc (N,3), valid (N,4) bool (chief always; 1-3 neighbours), u_nom (N,3), gamma (N,),
    G, h: rows without the box (N,7,3), (N,7) (the filter's layout, box passed to the solver);
    G_box, h_box: the same with the six box rows appended (N,13,3), (N,13).
    The discrete-time speed row is enabled (linearised at a random admissible a1).
    """
    p = params or RTAParams()
    rng = np.random.default_rng(seed)
    M = MAX_NEIGHBOURS + 1
    own = np.zeros((N, 6))
    own[:, :3] = _unit(rng, N) * rng.uniform(30, 400, (N, 1))
    own[:, 3:] = _unit(rng, N) * rng.uniform(0, 8, (N, 1))
    others = np.zeros((N, M, 6))
    others_acc = np.zeros((N, M, 3))
    valid = np.zeros((N, M), bool)
    valid[:, 0] = True
    n_nb = rng.integers(1, MAX_NEIGHBOURS + 1, size=N)
    for j in range(1, M):
        others[:, j, :3] = own[:, :3] + _unit(rng, N) * rng.uniform(30, 400, (N, 1))
        others[:, j, 3:] = _unit(rng, N) * rng.uniform(0, 8, (N, 1))
        others_acc[:, j] = _unit(rng, N) * rng.uniform(0, p.a_c, (N, 1))
        valid[:, j] = j <= n_nb
    own_acc = _unit(rng, N) * rng.uniform(0, p.a_c, (N, 1))
    a1 = _unit(rng, N) * rng.uniform(0, p.a_c, (N, 1))
    u_nom = rng.uniform(-1.5, 1.5, (N, 3))
    gamma = 10.0 ** rng.uniform(2, 8, N)

    def rows(include_box):
        f = jax.vmap(
            lambda o, ot, oa, ac, v, a: rta_rows(
                o, ot, oa, ac, n, p, valid=v, a1=a, include_box=include_box
            )
        )
        G, h = f(*map(jnp.asarray, (own, others, others_acc, own_acc, valid, a1)))
        return np.asarray(G), np.asarray(h)

    G, h = rows(False)
    G_box, h_box = rows(True)
    return dict(
        own=own,
        others=others,
        others_acc=others_acc,
        own_acc=own_acc,
        valid=valid,
        a1=a1,
        u_nom=u_nom,
        gamma=gamma,
        G=G,
        h=h,
        G_box=G_box,
        h_box=h_box,
    )


def hard_infeasible(G, h, f_c: float = 1.0):
    """Certificate (N,) bool: some row needs more than the box allows (h_k > f_c |G_k|_1)."""
    return np.any(h > f_c * np.sum(np.abs(G), axis=-1) + 1e-9, axis=-1)


def quadprog_reference(G, h, u_nom, gamma):
    """Reference minimiser (3,) by quadprog on the explicit-slack QP, scaled.

    Variables (u, psi) with psi_k = sqrt(gamma) phi_k and unit-normalised rows, so the Hessian
    is the identity and every constraint has unit scale: min |u - u_nom|^2 + |psi|^2 s.t.
    G_k u / |G_k| - psi_k / (sqrt(gamma) |G_k|) >= h_k / |G_k|. Inert rows (G_k = 0) dropped.
    Needs the `quadprog` package (a development dependency).
    """
    import quadprog

    G, h = np.asarray(G, np.float64), np.asarray(h, np.float64)
    keep = np.any(G != 0, axis=1)
    G, h = G[keep], h[keep]
    k = h.shape[0]
    nrm = np.linalg.norm(G, axis=1)
    C = np.zeros((3 + k, k))
    C[:3] = (G / nrm[:, None]).T
    C[3:] = -np.eye(k) / (np.sqrt(gamma) * nrm)[None, :]
    q = np.concatenate([np.asarray(u_nom, np.float64), np.zeros(k)])
    return quadprog.solve_qp(np.eye(3 + k), q, C, h / nrm, 0)[0][:3]
