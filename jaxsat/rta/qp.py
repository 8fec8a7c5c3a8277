"""Exact solver of the RTA's relaxed (slack-penalised) quadratic program, float64.

Problem, for k constraint rows G u >= h (G (k, 3), h (k,)), nominal u_nom (3,), penalty gamma:

    minimise_{u, phi}  |u - u_nom|^2 + gamma |phi|^2   subject to  G u - h >= phi.

The slack is free with a quadratic penalty, so phi* = min(0, G u - h) and the problem is

    minimise_u  F(u) = |u - u_nom|^2 + gamma * sum_k max(0, h_k - G_k u)^2,

strictly convex, continuously differentiable and piecewise quadratic. An optional thrust box
|u_i| <= box_i is the same as the six rows +-e_i u >= -box_i (slack-penalised alike) and is
handled in closed form (a diagonal term), which makes the filter's QPs ~40% cheaper.

Method: semismooth Newton (active-set) iteration. On the active set A(u) = {k : h_k - G_k u > 0}
(and the box axes with |u_i| > box_i) the piece is a ridge least-squares problem, solved in
closed form by three Householder reflections of the stacked (k + 3) x 4 matrix
[sqrt(gamma) G_A, sqrt(gamma) r_A; I, 0] -- never the normal equations, whose conditioning
(gamma |G|^2 ~ 1e13) costs ~1e-3 of accuracy. Each Newton direction is followed by an exact
line search of the piecewise-quadratic F along it (all breakpoints evaluated). The iteration
count is static, so the solver is branch-free under jit and vmap. Gradients: the iterations run
under stop_gradient and the returned value is the piece solve on the final active set, a smooth
function of (G, h, u_nom, gamma, box), so jax.grad is the exact derivative of the minimiser
away from active-set switches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "DEFAULT_ITERS",
    "piece_solve",
    "qp_objective",
    "qp_residual",
    "solve_relaxed_qp",
]

DEFAULT_ITERS = 14  # Newton iterations; tests/test_rta_qp.py shows <= 12 suffice on 10^4 cases


def _mv(G, u):
    """G (k,3) times u (3,) as an elementwise reduction (fuses under vmap; no batched dot)."""
    return jnp.sum(G * u[None, :], axis=-1)


def _box_excess(u, box):
    """u - clip(u, -box, box): the box violation per axis (3,)."""
    return u - jnp.clip(u, -box, box)


def qp_objective(G, h, u_nom, gamma, u, box=None):
    """F(u) = |u - u_nom|^2 + gamma sum max(0, h - G u)^2 [+ box term] -> ()."""
    viol = jnp.maximum(h - _mv(G, u), 0.0)
    f = jnp.sum((u - u_nom) ** 2) + gamma * jnp.sum(viol**2)
    if box is not None:
        f = f + gamma * jnp.sum(_box_excess(u, box) ** 2)
    return f


def _ridge_ls(G, r, sg, mask):
    """argmin_y |y|^2 + sg^2 |G_A y - r_A|^2 (A = mask) -> y (3,), by Householder QR.

    The stacked matrix [sg G_A, sg r_A; I, 0] has its heavy rows first; every pivot column
    has norm >= sigma_min >= 1, so no division by zero (and finite gradients).
    """
    dtype = G.dtype
    k = G.shape[0]
    w = jnp.where(mask, sg, 0.0).astype(dtype)
    eye = jnp.eye(3, dtype=dtype)
    cols = [jnp.concatenate([w * G[:, c], eye[c]]) for c in range(3)]
    cols.append(jnp.concatenate([w * r, jnp.zeros((3,), dtype)]))
    n = k + 3
    R = [[None] * 4 for _ in range(3)]
    for j in range(3):
        x = cols[j] if j == 0 else jnp.where(jnp.arange(n) >= j, cols[j], 0.0)
        xj = cols[j][j]
        nrm2 = jnp.sum(x * x)
        nrm = jnp.sqrt(nrm2)
        alpha = jnp.where(xj >= 0, -nrm, nrm)
        v = x - alpha * jnp.eye(n, dtype=dtype)[j]
        f = 1.0 / (nrm2 + nrm * jnp.abs(xj))  # = 2 / |v|^2
        R[j][j] = alpha
        for c in range(j + 1, 4):
            cols[c] = cols[c] - (f * jnp.sum(v * cols[c])) * v
            R[j][c] = cols[c][j]
    y2 = R[2][3] / R[2][2]
    y1 = (R[1][3] - R[1][2] * y2) / R[1][1]
    y0 = (R[0][3] - R[0][1] * y1 - R[0][2] * y2) / R[0][0]
    return jnp.stack([y0, y1, y2])


@jax.jit
def piece_solve(G, h, u_nom, gamma, mask, *, box=None, box_mask=None):
    """Minimiser of one quadratic piece of F -> u (3,). Differentiable.

    Rows A = mask (k,) bool enter as gamma (h_k - G_k u)^2. With box (3,), box_mask (3,) in
    {-1, 0, +1} marks the axes beyond the box (0: free; +-1: u_i beyond +-box_i), which enter
    as gamma (u_i -+ box_i)^2, in closed form: a diagonal term and a column scaling.
    """
    sg = jnp.sqrt(gamma)
    if box is None:
        return u_nom + _ridge_ls(G, h - _mv(G, u_nom), sg, mask)
    on = box_mask != 0
    D = 1.0 + jnp.where(on, gamma, 0.0)
    c = jnp.where(on, (u_nom + gamma * box_mask * box) / D, u_nom)
    isd = 1.0 / jnp.sqrt(D)
    y = _ridge_ls(G * isd[None, :], h - _mv(G, c), sg, mask)
    return c + isd * y


def _masks(G, h, u, box):
    mask = (h - _mv(G, u)) > 0
    if box is None:
        return mask, None
    return mask, jnp.where(u > box, 1.0, jnp.where(u < -box, -1.0, 0.0)).astype(u.dtype)


def _line_search(G, h, u_nom, gamma, u, d, *, box=None):
    """Exact minimiser t >= 0 of F(u + t d) (piecewise quadratic in t) -> ()."""
    r = h - _mv(G, u)  # row k is active at t iff r_k - t s_k > 0
    s = _mv(G, d)
    c0 = jnp.sum(d * (u - u_nom))
    dd = jnp.sum(d * d)

    def half_slope(t):  # dF(u + t d)/dt / 2, nondecreasing in t; t (m,) -> (m,)
        act = jnp.maximum(r[None, :] - t[:, None] * s[None, :], 0.0)
        g = c0 + t * dd - gamma * jnp.sum(act * s[None, :], axis=1)
        if box is not None:
            x = u[None, :] + t[:, None] * d[None, :]
            g = g + gamma * jnp.sum(_box_excess(x, box) * d[None, :], axis=1)
        return g

    def ratio(num, den):
        return jnp.where(den != 0, jnp.maximum(num / jnp.where(den != 0, den, 1.0), 0.0), 0.0)

    parts = [jnp.zeros((1,), u.dtype), ratio(r, s)]
    if box is not None:
        parts += [ratio(box - u, d), ratio(-box - u, d)]
    cand = jnp.concatenate(parts)
    below = half_slope(cand) <= 0
    t_lo = jnp.max(jnp.where(below, cand, 0.0))
    t_hi = jnp.min(jnp.where(below, jnp.inf, cand))
    t_mid = jnp.where(jnp.isfinite(t_hi), 0.5 * (t_lo + t_hi), t_lo + 1.0)
    curv = dd + gamma * jnp.sum(jnp.where(r - t_mid * s > 0, s * s, 0.0))
    if box is not None:
        curv = curv + gamma * jnp.sum(jnp.where(jnp.abs(u + t_mid * d) > box, d * d, 0.0))
    g_lo = half_slope(t_lo[None])[0]
    t = jnp.where(curv > 0, t_lo - g_lo / jnp.where(curv > 0, curv, 1.0), t_lo)
    return jnp.clip(t, t_lo, t_hi)


def _newton_step(G, h, u_nom, gamma, box, u):
    """One semismooth Newton step -> (next iterate, converged flag)."""
    mask, bmask = _masks(G, h, u, box)
    u_a = piece_solve(G, h, u_nom, gamma, mask, box=box, box_mask=bmask)
    mask_a, bmask_a = _masks(G, h, u_a, box)
    done = jnp.all(mask_a == mask)
    if box is not None:
        done = done & jnp.all(bmask_a == bmask)
    d = u_a - u
    u_next = jnp.where(done, u_a, u + _line_search(G, h, u_nom, gamma, u, d, box=box) * d)
    return u_next, done


def _newton_iterations(G, h, u_nom, gamma, *, box, u0, iters, early_exit):
    """iters Newton steps (early_exit: a while loop that stops once the active set is
    self-consistent, i.e. at the exact minimiser, with iters as the cap)."""
    if not early_exit:
        return jax.lax.fori_loop(
            0, iters, lambda _, u: _newton_step(G, h, u_nom, gamma, box, u)[0], u0
        )
    return _newton_while(G, h, u_nom, gamma, box, u0, jnp.int32(iters))


@jax.jit
def _newton_while(G, h, u_nom, gamma, box, u0, iters):
    """The early-exit iterations, at most iters () int32 (data: the filter's passes with
    different caps share one traced program)."""

    def cond(c):
        return (c[1] < iters) & ~c[2]

    def body(c):
        u, k, _ = c
        u_next, done = _newton_step(G, h, u_nom, gamma, box, u)
        return u_next, k + 1, done

    # The counter and flag start from u0 (always 0 and False) so that under vmap the whole
    # carry is batched from the start: the batching rule then batches the body once, not three
    # times (a large part of tracing a filter).
    off = (u0[0] == u0[0]) & False  # False, NaN or not
    return jax.lax.while_loop(cond, body, (u0, off.astype(jnp.int32), off))[0]


def _prepare(G, h, u_nom, gamma, box):
    """Common dtype; a zero row (G_k = 0) is dropped: its h_k becomes inert (-1). Such a row
    adds the constant gamma max(0, h_k)^2 to F (same minimiser) but, with h_k > 0, its
    gamma-sized residual would enter the reflections and cost accuracy (two coincident agents
    give G = 0 with h > 0)."""
    dtype = jnp.result_type(G, h, u_nom, gamma, jnp.float32 if box is None else box)
    G, h, u_nom, gamma = (jnp.asarray(x, dtype) for x in (G, h, u_nom, gamma))
    h = jnp.where(jnp.any(G != 0, axis=-1), h, jnp.minimum(h, -1.0))
    if box is not None:
        box = jnp.broadcast_to(jnp.asarray(box, dtype), (3,))
    return G, h, u_nom, gamma, box


def solve_relaxed_qp(
    G,
    h,
    u_nom,
    gamma,
    *,
    box=None,
    u0=None,
    iters: int = DEFAULT_ITERS,
    early_exit: bool = False,
):
    """Exact minimiser of |u - u_nom|^2 + gamma |phi|^2 s.t. G u - h >= phi -> u (3,).

    G (k,3), h (k,) rows of G u >= h (k >= 1; a row G_k = 0 is dropped: inert padding when
    h_k < 0, and a constant of the objective otherwise);
    u_nom (3,); gamma () > 0. box: optional per-axis bound () or (3,) > 0, equivalent to the
    six extra rows +-u_i >= -box_i. u0 (3,): warm start (default u_nom). iters (static): the
    Newton iteration count -- fixed work; with early_exit=True it is a cap and the loop stops
    once the active set is self-consistent (under vmap: once every lane is), which is faster
    in closed loop where most QPs converge in 0-3 steps. jit/vmap/grad-able; gradients are
    exact away from active-set switches.
    """
    G, h, u_nom, gamma, box = _prepare(G, h, u_nom, gamma, box)
    start = u_nom if u0 is None else jnp.asarray(u0, u_nom.dtype)
    sg = jax.lax.stop_gradient
    sbox = None if box is None else sg(box)
    args = (sg(G), sg(h), sg(u_nom), sg(gamma))
    u_it = _newton_iterations(*args, box=sbox, u0=sg(start), iters=iters, early_exit=early_exit)
    mask, bmask = _masks(sg(G), sg(h), u_it, sbox)
    u = piece_solve(G, h, u_nom, gamma, mask, box=box, box_mask=bmask)
    # Safeguard (only matters if iters was too small to converge): never return a point worse
    # than the last iterate, which the exact line searches make monotonically decreasing in F.
    f_it = qp_objective(*args, u_it, sbox)
    worse = qp_objective(*args, sg(u), sbox) > f_it + 1e-9 * (1.0 + f_it)
    return jnp.where(worse, u_it, u)


def qp_residual(G, h, u_nom, gamma, u, box=None):
    """Optimality residual of u -> () N: max-norm of one more Newton step, |u - P(A(u))|_inf.

    Zero exactly at the minimiser (u minimises the quadratic piece of its own active set iff
    it satisfies the optimality conditions of F); computed stably (no gamma-sized gradients).
    """
    G, h, u_nom, gamma, box = _prepare(G, h, u_nom, gamma, box)
    mask, bmask = _masks(G, h, u, box)
    return jnp.max(jnp.abs(piece_solve(G, h, u_nom, gamma, mask, box=box, box_mask=bmask) - u))
