"""The relaxed RTA QP solver against quadprog (explicit slack variables), objective values,
finite-difference gradients, vmap/jit behaviour and degenerate inputs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.harness.rta_instances import hard_infeasible, quadprog_reference, random_instances
from jaxsat.plants.cw import N_DEFAULT
from jaxsat.rta import RTAParams, qp_objective, qp_residual, rta_rows, solve_relaxed_qp
from jaxsat.rta.qp import DEFAULT_ITERS

N_INST = 10_000


@pytest.fixture(scope="module")
def inst():
    d = random_instances(N_INST, seed=2024)
    d["ref"] = np.stack(
        [
            quadprog_reference(d["G_box"][i], d["h_box"][i], d["u_nom"][i], d["gamma"][i])
            for i in range(N_INST)
        ]
    )
    return d


def _solver(box, iters=DEFAULT_ITERS, early_exit=False):
    def one(G, h, a, g):
        return solve_relaxed_qp(G, h, a, g, box=box, iters=iters, early_exit=early_exit)

    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def solved(inst):
    """Solutions with the box as rows (generic path) and in closed form (filter path)."""
    u_rows = np.asarray(_solver(None)(inst["G_box"], inst["h_box"], inst["u_nom"], inst["gamma"]))
    u_box = np.asarray(_solver(1.0)(inst["G"], inst["h"], inst["u_nom"], inst["gamma"]))
    return u_rows, u_box


def test_instance_set_covers_the_spec_ranges(inst):
    assert inst["gamma"].min() < 1e3 and inst["gamma"].max() > 1e7
    n_nb = inst["valid"][:, 1:].sum(1)
    assert set(np.unique(n_nb)) == {1, 2, 3}
    frac_inf = hard_infeasible(inst["G_box"], inst["h_box"]).mean()
    assert frac_inf > 0.05, frac_inf  # hard-infeasible instances are included


def test_matches_quadprog_generic_rows(inst, solved):
    err = np.abs(solved[0] - inst["ref"]).max()
    assert err <= 1e-6, err


def test_matches_quadprog_closed_form_box(inst, solved):
    err = np.abs(solved[1] - inst["ref"]).max()
    assert err <= 1e-6, err
    infeasible = hard_infeasible(inst["G_box"], inst["h_box"])
    assert np.abs(solved[1] - inst["ref"])[infeasible].max() <= 1e-6


def test_objective_never_above_reference(inst, solved):
    f = jax.jit(jax.vmap(qp_objective))
    args = (inst["G_box"], inst["h_box"], inst["u_nom"], inst["gamma"])
    f_ours = np.asarray(f(*args, solved[0]))
    f_ref = np.asarray(f(*args, inst["ref"]))
    assert np.all(f_ours <= f_ref * (1 + 1e-9) + 1e-12)


def test_residual_zero_at_solution_and_positive_elsewhere(inst, solved):
    res = jax.jit(jax.vmap(lambda G, h, a, g, u: qp_residual(G, h, a, g, u, box=1.0)))
    args = (inst["G"], inst["h"], inst["u_nom"], inst["gamma"])
    assert np.max(np.asarray(res(*args, solved[1]))) <= 1e-9
    off = np.asarray(res(*args, solved[1] + 1e-3))
    assert np.all(off > 1e-5)


def test_default_iterations_have_margin_and_early_exit_agrees(inst, solved):
    """Two iterations fewer than the default is still exact here; early exit is identical."""
    args = (inst["G"], inst["h"], inst["u_nom"], inst["gamma"])
    u_less = np.asarray(_solver(1.0, iters=DEFAULT_ITERS - 2)(*args))
    assert np.abs(u_less - inst["ref"]).max() <= 1e-6
    u_ee = np.asarray(_solver(1.0, early_exit=True)(*args))
    assert np.abs(u_ee - solved[1]).max() <= 1e-12


def test_nested_vmap_and_shapes(inst):
    E, A = 4, 5
    sl = slice(0, E * A)
    G = jnp.asarray(inst["G"][sl]).reshape(E, A, -1, 3)
    h = jnp.asarray(inst["h"][sl]).reshape(E, A, -1)
    a = jnp.asarray(inst["u_nom"][sl]).reshape(E, A, 3)
    g = jnp.asarray(inst["gamma"][sl]).reshape(E, A)
    f = jax.jit(jax.vmap(jax.vmap(lambda *x: solve_relaxed_qp(*x, box=1.0))))
    u = f(G, h, a, g)
    assert u.shape == (E, A, 3) and u.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(u).reshape(-1, 3), inst["ref"][sl], atol=1e-6)


def test_single_row_closed_form():
    """One row: u = a + g gamma (h - g.a)^+ / (1 + gamma |g|^2) exactly."""
    rng = np.random.default_rng(0)
    C = 50
    g = rng.normal(size=(C, 3)) * 10
    a = rng.normal(size=(C, 3))
    hh = np.einsum("ij,ij->i", g, a) + rng.normal(size=C) * 5
    gam = 10.0 ** rng.uniform(0, 8, C)
    u = np.asarray(jax.jit(jax.vmap(solve_relaxed_qp))(g[:, None], hh[:, None], a, gam))
    viol = np.maximum(hh - np.einsum("ij,ij->i", g, a), 0.0)
    want = a + g * (gam * viol / (1 + gam * np.einsum("ij,ij->i", g, g)))[:, None]
    np.testing.assert_allclose(u, want, rtol=0, atol=1e-12)
    assert np.any(viol == 0) and np.all(u[viol == 0] == a[viol == 0])  # satisfied: u = a


# ----------------------------------------------------------------------------- gradients


def _grad_and_fd(fun, x0, data, eps):
    """Per case c: jax.grad of scalar fun(x, *data) at x0[c] and central differences in every
    coordinate. x0 (C, ...); data: tuple of (C, ...) arrays. One compile each, all vmapped."""
    shape = x0.shape[1:]
    size = int(np.prod(shape))
    g = np.asarray(jax.jit(jax.vmap(jax.grad(fun)))(x0, *data))
    assert np.all(np.isfinite(g))
    E = jnp.asarray(np.eye(size).reshape((size,) + shape) * eps)
    pts = jnp.concatenate([x0[:, None] + E[None], x0[:, None] - E[None]], axis=1)
    inner = jax.vmap(fun, in_axes=(0,) + (None,) * len(data))
    vals = np.asarray(jax.jit(jax.vmap(inner))(pts, *data))
    fd = ((vals[:, :size] - vals[:, size:]) / (2 * eps)).reshape(g.shape)
    return g, fd


def _active_masks(G, h, u):
    return np.concatenate([(h - G @ u) > 0, np.abs(u) > 1.0])


@pytest.fixture(scope="module")
def grad_cases(inst):
    """Instances whose active set is stable under +-1e-4 perturbations (away from switches),
    mixing unconstrained, constrained and hard-infeasible ones."""
    rng = np.random.default_rng(7)
    idx = rng.permutation(N_INST)[:400]
    picked = []
    for i in idx:
        G, h, u = inst["G"][i], inst["h"][i], inst["ref"][i]
        r = h - G @ u
        margin = np.min(
            np.abs(np.concatenate([r / np.linalg.norm(G, axis=1).clip(1e-9), np.abs(u) - 1.0]))
        )
        if margin > 1e-3 and (_active_masks(G, h, u).any() or len(picked) % 4 == 0):
            picked.append(i)
        if len(picked) == 12:
            break
    assert len(picked) == 12
    return picked


def test_grad_wrt_nominal_matches_fd(inst, grad_cases):
    w = jnp.array([0.3, -1.1, 0.7])

    def fun(a, G, h, g):
        return w @ solve_relaxed_qp(G, h, a, g, box=1.0)

    data = tuple(jnp.asarray(inst[k][grad_cases]) for k in ("G", "h", "gamma"))
    grad, fd = _grad_and_fd(fun, jnp.asarray(inst["u_nom"][grad_cases]), data, 1e-6)
    for c in range(len(grad_cases)):
        np.testing.assert_allclose(grad[c], fd[c], rtol=1e-4, atol=1e-8 * (1 + np.abs(fd[c]).max()))


def test_grad_wrt_states_through_rows_matches_fd(inst, grad_cases):
    """d(w.u)/d(own state) and d/d(other agents' states) through rta_rows and the solver."""
    p = RTAParams()
    w = jnp.array([-0.4, 0.9, 0.5])
    keys = ("own", "others", "others_acc", "own_acc", "valid", "a1", "u_nom", "gamma")
    d = {k: jnp.asarray(inst[k][grad_cases]) for k in keys}

    def u_of(own, others, oacc, own_acc, valid, a1, a, g):
        G, h = rta_rows(own, others, oacc, own_acc, N_DEFAULT, p, valid=valid, a1=a1)
        return w @ solve_relaxed_qp(G, h, a, g, box=1.0)

    def fun(x, *rest):  # x = [own (6), others (4*6)]
        return u_of(x[:6], x[6:].reshape(-1, 6), *rest)

    x0 = jnp.concatenate([d["own"], d["others"].reshape(len(grad_cases), -1)], axis=1)
    gr, fd = _grad_and_fd(fun, x0, tuple(d[k] for k in keys[2:]), 1e-5)
    for c in range(len(grad_cases)):
        np.testing.assert_allclose(gr[c], fd[c], rtol=1e-4, atol=1e-7 * (1 + np.abs(fd[c]).max()))


def test_grad_finite_at_degenerate_inputs():
    """Inert rows, u_nom exactly on a row boundary, zero direction rows: no NaN."""
    G = jnp.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]])
    h = jnp.array([-1.0, 0.5, -2.0])
    a = jnp.array([0.5, 0.0, 2.0])  # on the boundary of row 1 and outside the box in z

    def fun(G, h, a, g):
        return jnp.sum(solve_relaxed_qp(G, h, a, g, box=1.0) ** 2)

    grads = jax.grad(fun, argnums=(0, 1, 2, 3))(G, h, a, 1e6)
    for gr in grads:
        assert np.all(np.isfinite(np.asarray(gr)))


def test_zero_rows_are_dropped_exactly():
    """Two coincident agents give a collision row G = 0 with h > 0 (a constant of F): the
    minimiser matches the reference (which drops the row) to 1e-12 at every gamma and h."""
    rng = np.random.default_rng(5)
    for gamma in (1e2, 1e6, 1e8):
        for h0 in (1.0, 1e3):
            G = np.concatenate([np.zeros((1, 3)), rng.normal(size=(3, 3))])
            h = np.concatenate([[h0], rng.normal(size=3)])
            a = rng.normal(size=3)
            ref = quadprog_reference(G, h, a, gamma)
            u = np.asarray(solve_relaxed_qp(jnp.asarray(G), jnp.asarray(h), jnp.asarray(a), gamma))
            assert np.max(np.abs(u - ref)) < 1e-12, (gamma, h0, u - ref)
            ub = np.asarray(solve_relaxed_qp(G, h, a, gamma, box=1.0, early_exit=True))
            refb = quadprog_reference(
                np.concatenate([G, np.eye(3), -np.eye(3)]),
                np.concatenate([h, -np.ones(6)]),
                a,
                gamma,
            )
            assert np.max(np.abs(ub - refb)) < 1e-12, (gamma, h0, ub - refb)


def test_coincident_agents_filter_is_exact():
    """The filter with two coincident deputies: every QP agrees with the reference."""
    from jaxsat.rta import RTAFilter
    from jaxsat.rta.barriers import rta_rows

    rel = jnp.array([[100.0, 0, 0, 1.0, 0, 0], [100.0, 0, 0, -0.5, 0.2, 0]])
    acc = jnp.zeros((2, 3))
    nominal = jnp.array([[0.3, -0.2, 0.1], [-0.4, 0.5, 0.0]])
    p = RTAParams.pure()
    u, info = RTAFilter(p)(rel, acc, nominal, N_DEFAULT)
    others = jnp.concatenate([rel, jnp.zeros((1, 6))])
    oacc = jnp.concatenate([acc, jnp.zeros((1, 3))])
    for i in range(2):
        valid = jnp.array([j != i for j in range(3)])
        G, h = rta_rows(rel[i], others, oacc, acc[i], N_DEFAULT, p, valid=valid, include_box=True)
        ref = quadprog_reference(np.asarray(G), np.asarray(h), np.asarray(nominal[i]), p.gamma3)
        assert np.max(np.abs(np.asarray(u[i]) - np.clip(ref, -1, 1))) < 1e-12
