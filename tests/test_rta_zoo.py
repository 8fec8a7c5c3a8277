"""The RTA zoo against independent references: the constraint formulas by hand in numpy, finite
differences, scipy's matrix exponential and Riccati solver, and quadprog on the same rows.

The peer (run-time-assurance) is never imported: benchmarks/rta_parity.py compares against it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import quadprog
import scipy.linalg

from jaxsat.rta import zoo
from jaxsat.rta.zoo.backup import CWHSystem, StopLQR

M, N = 12.0, 0.001027
N_STATES = 48


def _states(seed, n, dim, v1):
    rng = np.random.default_rng(seed)

    def unit(k):
        v = rng.normal(size=(n, k))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    r = 10.0 ** rng.uniform(0.0, 3.5, n)
    speed = rng.uniform(0.0, 1.5, n) * (0.2 + v1 * r)
    x = np.concatenate([unit(dim) * r[:, None], unit(dim) * speed[:, None]], axis=1)
    return x, rng.uniform(-1.0, 1.0, (n, dim))


def _cw(dim):
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * N**2, 2 * N, -2 * N, -(N**2)
    B = np.zeros((6, 3))
    B[3:] = np.eye(3) / M
    if dim == 2:
        i = [0, 1, 3, 4]
        return A[np.ix_(i, i)], B[np.ix_(i, [0, 1])]
    return A, B


def _zoh(dim, dt=1.0):
    A, B = _cw(dim)
    d, k = A.shape[0], B.shape[1]
    E = np.zeros((d + k, d + k))
    E[:d, :d], E[:d, d:] = A, B
    F = scipy.linalg.expm(E * dt)
    return F[:d, :d], F[:d, d:]


def _lqr(dim):
    """K by the Hamiltonian's stable invariant subspace (not scipy's CARE solver)."""
    A, B = _cw(dim)
    d = A.shape[0]
    Q, Rinv = 0.05 * np.eye(d), np.eye(B.shape[1]) / 1000.0
    H = np.block([[A, -B @ Rinv @ B.T], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    S = V[:, w.real < 0]
    P = np.real(S[d:] @ np.linalg.inv(S[:d]))
    return Rinv @ B.T @ P


# --- the peer's constraint formulas, by hand (numpy) --------------------------------------
def _h_by_hand(x, dim):
    """[rel_vel (with bias -1e-4), axis speeds] -> (n, 1 + dim), and their alphas."""
    v1 = (4.0 if dim == 3 else 2.0) * N
    r = np.sqrt(np.sum(x[:, :dim] ** 2, 1) + 1e-5)
    v = np.sqrt(np.sum(x[:, dim:] ** 2, 1) + 1e-5)
    rel = 0.2 + v1 * r - v - 1e-4
    axes = [100.0 - x[:, dim + i] ** 2 for i in range(dim)]
    return np.stack([rel, *axes], 1)


def _grad_by_hand(x, dim):
    """dh/dx for each constraint -> (n, 1 + dim, d)."""
    v1 = (4.0 if dim == 3 else 2.0) * N
    r = np.sqrt(np.sum(x[:, :dim] ** 2, 1, keepdims=True) + 1e-5)
    v = np.sqrt(np.sum(x[:, dim:] ** 2, 1, keepdims=True) + 1e-5)
    g_rel = np.concatenate([v1 * x[:, :dim] / r, -x[:, dim:] / v], 1)
    gs = [g_rel]
    for i in range(dim):
        g = np.zeros_like(x)
        g[:, dim + i] = -2.0 * x[:, dim + i]
        gs.append(g)
    return np.stack(gs, 1)


def _alpha(h, dim, neg):
    """The peer's strengtheners per constraint column (alpha_negative = 10 alpha)."""
    c_rel = (0.05, 0.005) if dim == 3 else (0.01, 0.1)
    out = np.empty_like(h)
    out[:, 0] = c_rel[0] * h[:, 0] + c_rel[1] * h[:, 0] ** 3
    out[:, 1:] = 0.0005 * h[:, 1:] + 0.001 * h[:, 1:] ** 3
    return 10.0 * out if neg else out


def _hard_qp(G, b, u_des, u_max=1.0):
    """quadprog on min |u - u_des|^2, G u >= b, |u| <= u_max -> u or None (infeasible)."""
    k = u_des.shape[0]
    C = np.concatenate([G, np.eye(k), -np.eye(k)]).T
    bb = np.concatenate([b, -u_max * np.ones(k), -u_max * np.ones(k)])
    try:
        return quadprog.solve_qp(np.eye(k), u_des, C, bb, 0)[0]
    except ValueError:
        return None


@pytest.fixture(scope="module")
def filters():
    return {name: zoo.make(name) for name in zoo.names()}


@pytest.mark.parametrize("dim", [2, 3])
def test_constraint_values_and_gradients_by_hand(dim):
    cons = zoo.docking_constraints(dim, n=N)
    x, _ = _states(1, 32, dim, (4.0 if dim == 3 else 2.0) * N)
    x = x.reshape(4, 8, 2 * dim)  # batched over two leading axes
    h = np.stack([np.asarray(c.value(jnp.asarray(x))) for c in cons], -1)
    np.testing.assert_allclose(h.reshape(-1, 1 + dim), _h_by_hand(x.reshape(-1, 2 * dim), dim))
    g = np.stack([np.asarray(c.grad(jnp.asarray(x))) for c in cons], -2)
    np.testing.assert_allclose(
        g.reshape(-1, 1 + dim, 2 * dim), _grad_by_hand(x.reshape(-1, 2 * dim), dim), atol=1e-12
    )
    # and against central finite differences of the value
    x0 = x.reshape(-1, 2 * dim)[3]
    for c, gc in zip(cons, g.reshape(-1, 1 + dim, 2 * dim)[3]):
        fd = [
            (float(c.value(jnp.asarray(x0 + e))) - float(c.value(jnp.asarray(x0 - e)))) / 2e-5
            for e in 1e-5 * np.eye(2 * dim)
        ]
        np.testing.assert_allclose(gc, fd, rtol=1e-6, atol=1e-7)


def test_strengtheners_are_the_peers_polynomials():
    rel, xv, _, _ = zoo.docking_constraints(3, n=N)
    h = jnp.array([-2.0, -0.1, 0.0, 0.3, 5.0])
    np.testing.assert_allclose(rel.strengthen(h), 0.05 * h + 0.005 * h**3)
    np.testing.assert_allclose(rel.strengthen_negative(h), 10 * (0.05 * h + 0.005 * h**3))
    np.testing.assert_allclose(xv.strengthen(h), 0.0005 * h + 0.001 * h**3)
    assert rel.bias == -1e-4 and xv.bias == 0.0 and rel.bias_negative == -0.01


@pytest.mark.parametrize("dim", [2, 3])
def test_cw_step_is_the_exact_zoh_and_lqr_solves_the_care(dim):
    s = CWHSystem(dim, M, N)
    Phi, Gam = _zoh(dim, 1.0)
    x, u = _states(2, 16, dim, 4 * N)
    np.testing.assert_allclose(
        s.step(jnp.asarray(x), jnp.asarray(u), 1.0), x @ Phi.T + u @ Gam.T, rtol=1e-12, atol=1e-9
    )
    np.testing.assert_allclose(StopLQR(s).gain(), _lqr(dim), rtol=1e-7, atol=1e-12)
    K = _lqr(dim)
    err = np.concatenate([np.zeros_like(x[:, :dim]), x[:, dim:]], 1)
    np.testing.assert_allclose(StopLQR(s)(jnp.asarray(x)), -err @ K.T, rtol=1e-7, atol=1e-12)


def _explicit_rows(x, dim):
    A, B = _cw(dim)
    h = _h_by_hand(x[None], dim)[0]
    g = _grad_by_hand(x[None], dim)[0]
    neg = h < 0
    a = np.where(neg, _alpha(h[None], dim, True)[0] - 0.01, _alpha(h[None], dim, False)[0])
    return g @ B, -(g @ (A @ x)) - a


def _implicit_rows(x, dim, window=5.0, dt=1.0):
    A, B = _cw(dim)
    Phi, Gam = _zoh(dim, dt)
    K = _lqr(dim)
    Kf = np.concatenate([np.zeros((dim, dim)), K[:, dim:]], 1)
    J = A - B @ Kf
    traj, S = [x], [np.eye(2 * dim)]
    for _ in range(int(window / dt)):
        xb = traj[-1]
        traj.append(Phi @ xb + Gam @ np.clip(-Kf @ xb, -1, 1))
        S.append(S[-1] + dt * J @ S[-1])
    traj = np.array(traj)
    h = _h_by_hand(traj, dim)
    g = _grad_by_hand(traj, dim)
    al = _alpha(h, dim, False)
    Gs, bs = [], []
    for c in range(1 + dim):
        gS = np.einsum("nd,nde->ne", g[:, c], np.array(S))
        Gs.append(gS @ B)
        bs.append(-(gS @ (A @ x) + al[:, c]))
    return np.concatenate(Gs), np.concatenate(bs)


@pytest.mark.parametrize(
    "name,rows,n",
    [
        ("docking3d-explicit-optimization", _explicit_rows, N_STATES),
        ("docking2d-explicit-optimization", _explicit_rows, N_STATES),
        ("docking3d-implicit-optimization", _implicit_rows, 160),  # infeasible ones are rarer
    ],
)
def test_asif_matches_quadprog_on_hand_built_rows(filters, name, rows, n):
    filt = filters[name]
    dim = filt.system.dim
    x, u_des = _states(3, n, dim, (4.0 if dim == 3 else 2.0) * N)
    u, info = filt(x, u_des, 1.0)
    u, viol = np.asarray(u), np.asarray(info.violation)
    solved = failed = 0
    for i in range(n):
        G, b = rows(x[i], dim)
        ref = _hard_qp(G, b, u_des[i])
        if ref is None:  # the hard QP has no solution: jaxsat says so
            failed += 1
            assert viol[i] > 1e-6
            continue
        solved += 1
        np.testing.assert_allclose(u[i], np.clip(ref, -1, 1), atol=1e-6)
        assert viol[i] < 1e-6
        # attribution: a constraint binds iff it is in quadprog's active set
        C = np.concatenate([G, np.eye(dim), -np.eye(dim)]).T
        bb = np.concatenate([b, -np.ones(2 * dim)])
        act = set(quadprog.solve_qp(np.eye(dim), u_des[i], C, bb, 0)[5] - 1)
        n_pts = len(b) // (1 + dim)
        ref_bind = [any(r // n_pts == c for r in act if r < len(b)) for c in range(1 + dim)]
        ref_bind.append(any(r >= len(b) for r in act))
        assert list(np.asarray(info.binding[i])) == ref_bind
        assert bool(info.active[i]) == (np.linalg.norm(ref - u_des[i]) > 1e-2)
    assert solved > n // 2 and failed > 0  # both cases are exercised


@pytest.mark.parametrize("name", ["docking3d-explicit-switching", "docking3d-implicit-switching"])
def test_simplex_decisions_by_hand(filters, name):
    filt = filters[name]
    x, u_des = _states(4, N_STATES, 3, 4 * N)
    u, info = filt(x, u_des, 1.0)
    Phi, Gam = _zoh(3)
    Kf = np.concatenate([np.zeros((3, 3)), _lqr(3)[:, 3:]], 1)
    switched = 0
    for i in range(N_STATES):
        traj = [Phi @ x[i] + Gam @ u_des[i]]
        if "implicit" in name:
            for _ in range(5):
                traj.append(Phi @ traj[-1] + Gam @ np.clip(-Kf @ traj[-1], -1, 1))
        viol = np.any(_h_by_hand(np.array(traj), 3) < 0, axis=0)
        assert list(np.asarray(info.binding[i])) == list(viol)
        assert bool(info.active[i]) == viol.any()
        ref = np.clip(-Kf @ x[i], -1, 1) if viol.any() else u_des[i]
        np.testing.assert_allclose(u[i], ref, atol=1e-12)
        switched += viol.any()
    assert 0 < switched < N_STATES


def test_batching_and_gradients(filters):
    filt = filters["docking3d-explicit-optimization"]
    x, u_des = _states(5, 12, 3, 4 * N)
    flat, info = filt(x, u_des, 1.0)
    shaped, info2 = filt(x.reshape(3, 4, 6), u_des.reshape(3, 4, 3), 1.0)
    np.testing.assert_array_equal(np.asarray(shaped).reshape(12, 3), flat)
    assert info2.binding.shape == (3, 4, 5) and info2.active.shape == (3, 4)
    chunked, _ = dataclasses.replace(filt, chunk=5)(x, u_des, 1.0)  # 12 = 2 chunks + 2
    np.testing.assert_allclose(chunked, flat, atol=1e-12)
    # jit and vmap compose; gradient of the filtered action wrt the desired one vs finite
    # differences at a state where a constraint binds and the QP is feasible
    i = int(np.flatnonzero(np.asarray(info.binding[:, 0]) & (np.asarray(info.violation) < 1e-9))[0])
    f = jax.jit(lambda s, u: filt(s, u, 1.0)[0])
    jac = jax.jacfwd(f, argnums=1)(jnp.asarray(x[i]), jnp.asarray(u_des[i]))
    fd = np.stack(
        [
            (np.asarray(f(x[i], u_des[i] + e)) - np.asarray(f(x[i], u_des[i] - e))) / 2e-6
            for e in 1e-6 * np.eye(3)
        ],
        1,
    )
    np.testing.assert_allclose(jac, fd, atol=1e-5)
    vm = jax.vmap(f)(jnp.asarray(x), jnp.asarray(u_des))
    np.testing.assert_allclose(vm, flat, atol=1e-12)
    fr = zoo.binding_fractions(info, filt.names)
    assert set(fr) == {f"rta_binding_{k}" for k in filt.names}
    np.testing.assert_allclose(fr["rta_binding_rel_vel"], np.mean(np.asarray(info.binding[:, 0])))


def test_make_rejects_bad_input(filters):
    with pytest.raises(ValueError, match="unknown zoo filter"):
        zoo.make("docking4d")
    with pytest.raises(ValueError, match="unknown parameter"):
        zoo.make("docking3d-explicit-switching", gamma=1.0)
    with pytest.raises(ValueError, match="v0 must be a finite number >= 0"):
        zoo.make("docking3d-explicit-optimization", v0=-1.0)
    with pytest.raises(ValueError, match="qp_iters"):
        zoo.make("docking3d-explicit-optimization", qp_iters=0)
    filt = filters["docking3d-explicit-switching"]
    with pytest.raises(ValueError, match="step_size"):
        filt(np.zeros(6), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="state must be"):
        filt(np.zeros(4), np.zeros(3), 1.0)


def test_zoo_filter_in_the_closed_loop():
    from jaxsat.loop import ClosedLoop
    from jaxsat.plants.cw import CWPlant

    plant = CWPlant()
    filt = zoo.make("docking3d-explicit-optimization", m=plant.mass, n=plant.n)
    loop = ClosedLoop(plant, rta=zoo.ZooRTA(filt, step_size=plant.dt))
    rel = jnp.asarray([[30.0, 5.0, 0.0, -0.5, 0.1, 0.0], [-80.0, 0.0, 10.0, 0.2, 0.0, 0.0]])
    ls = loop.init(rel, jax.random.PRNGKey(0))
    action = jnp.asarray([[-1.0, 0.0, 0.0], [jnp.nan, 0.0, 0.0]])
    _, info = jax.jit(loop.step)(ls, action)
    ref, ref_info = filt(rel[:1], action[:1], plant.dt)
    np.testing.assert_allclose(info.applied[:1], ref, atol=1e-12)
    assert bool(ref_info.active[0]) and float(info.rta_active[0]) == 1.0
    np.testing.assert_array_equal(info.applied[1], 0.0)  # non-finite nominal: zero thrust
    assert info.rta_fault.tolist() == [0.0, 1.0]


# --- inspection1v1: the eight constraints by hand (numpy, PSM by scipy expm) ---------------
def _insp_h_by_hand(s):
    """The peer's eight inspection constraint values with their biases, for one state (8,)."""
    p, v, ang = s[:3], s[3:6], s[6]
    v1, r_max, R, fov = 2 * N, 1000.0, 10.0, np.pi / 3
    a_max = 1.0 / M - 3 * N**2 * r_max - 2 * N * min(1.0, 0.2 + v1 * r_max)
    r = np.linalg.norm(p)
    rel = 0.2 + v1 * np.sqrt(r**2 + 1e-5) - np.sqrt(v @ v + 1e-5) - 1e-3
    # Sun cone: distance from p to the cone about c (half-angle fov/2), and the cone point's
    # velocity as the cone turns at -n about z
    c = -np.array([np.cos(ang), np.sin(ang), 0.0])
    th = fov / 2
    ang_pc = np.arccos(np.clip(c @ p / r, -1, 1))
    d = r * np.sin(ang_pc - th)
    axis = c @ p
    perp = p - axis * c
    e = perp / np.linalg.norm(perp)  # unit vector from the axis towards p
    gen = np.cos(th) * c + np.sin(th) * e  # the cone's generator in the plane of p
    proj = (p @ gen) * gen  # nearest point on the cone
    dv = v - np.cross([0.0, 0.0, -N], proj)
    sign = 1.0 if d >= 0 else -1.0
    sun = sign * np.sqrt(2 * a_max * abs(d)) + (p - proj) @ dv / d - 1e-3
    keep_in = np.sign(r_max - r) * np.sqrt(2 * a_max * abs(r_max - r)) - p @ v / r - 1e-3
    drift, x = [], s[:6]
    for _ in range(100):  # free drift at t = 1..100 s: expm(A t) = expm(A)^t
        x = _PHI1 @ x
        drift.append(np.linalg.norm(x[:3]))
    psm = min(drift) - R
    axes = [1.0 - v[i] ** 2 - 1e-3 for i in range(3)]
    coll = np.sign(r - R) * np.sqrt(2 * a_max * abs(r - R)) + p @ v / r
    return np.array([rel, sun, keep_in, psm, *axes, coll])


_PHI1 = scipy.linalg.expm(_cw(3)[0])


def _insp_states(seed, n):
    rng = np.random.default_rng(seed)
    p, v = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    p *= (rng.uniform(5.0, 1200.0, n) / np.linalg.norm(p, axis=1))[:, None]
    v *= (rng.uniform(0.0, 1.5, n) / np.linalg.norm(v, axis=1))[:, None]
    extra = np.stack([rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 20, n)], 1)
    return np.concatenate([p, v, extra], 1), rng.uniform(-1, 1, (n, 3))


def test_inspection_constraints_and_filter_by_hand(filters):
    filt = filters["inspection1v1"]
    assert filt.names[:-1] == (
        "rel_vel", "sun", "r_max", "PSM", "x_vel", "y_vel", "z_vel", "chief_collision"
    )  # fmt: skip
    x, u_des = _insp_states(6, 24)
    u, info = filt(x, u_des, 1.0)
    B = np.concatenate([_cw(3)[1], np.zeros((2, 3))])
    solved = 0
    for i in range(len(x)):
        h = _insp_h_by_hand(x[i])
        np.testing.assert_allclose(np.asarray(info.values[i]), h, rtol=1e-9, atol=1e-9)
        # the explicit-ASIF rows with central-difference gradients of the hand values
        g = np.stack(
            [
                (_insp_h_by_hand(x[i] + e) - _insp_h_by_hand(x[i] - e)) / 2e-6
                for e in 1e-6 * np.eye(8)
            ],
            1,
        )
        f = np.concatenate([_cw(3)[0] @ x[i, :6], [-N, 0.0]])
        alpha = np.array([(0.05, 0.005), (0.001, 0.0001), (0.01, 0.001), (0.01, 0.001),
                          (0.1, 0.01), (0.1, 0.01), (0.1, 0.01), (0.01, 0.001)])  # fmt: skip
        a = alpha[:, 0] * h + alpha[:, 1] * h**3
        a = np.where(h < 0, 10 * a - 0.01, a)
        ref = _hard_qp(g @ B, -(g @ f) - a, u_des[i])
        if ref is None:
            assert float(info.violation[i]) > 1e-6
            continue
        solved += 1
        np.testing.assert_allclose(u[i], np.clip(ref, -1, 1), atol=2e-5)
    assert solved >= len(x) // 2


def test_lincs_is_the_papers_filter_per_batch_element():
    from jaxsat.constants import N_DEFAULT
    from jaxsat.dynamics.cw import cw_drift
    from jaxsat.rta import RTAFilter, RTAParams

    filt = zoo.make("lincs", preset="pure")
    rng = np.random.default_rng(7)
    rel = np.concatenate([rng.uniform(-120, 120, (3, 2, 3)), rng.uniform(-3, 3, (3, 2, 3))], -1)
    u_des = rng.uniform(-1, 1, (3, 2, 3))
    u, info = filt(rel, u_des, 1.0)
    assert u.shape == (3, 2, 3) and info.binding.shape == (3, 2, 5)
    ref_filter = jax.jit(RTAFilter(RTAParams.pure()))
    for b in range(3):  # the measured acceleration is the one u_des would give (module doc)
        acc = cw_drift(rel[b], N_DEFAULT) + np.clip(u_des[b], -1, 1)
        ref, ref_info = ref_filter(rel[b], acc, u_des[b], N_DEFAULT)
        np.testing.assert_allclose(u[b], ref, atol=1e-12)
        s = np.asarray(ref_info.slack)
        np.testing.assert_array_equal(info.binding[b, :, 1], s[:, 3] < 0)  # speed row
        np.testing.assert_array_equal(info.binding[b, :, 0], np.any(s[:, :3] < 0, axis=1))
    assert np.asarray(info.binding[..., 1]).any()  # the speed row binds somewhere
    with pytest.raises(ValueError, match="preset must be one of"):
        zoo.make("lincs", preset="fast")


def test_implicit_asif_is_differentiable_in_the_state(filters):
    filt = filters["docking3d-implicit-optimization"]
    x, u_des = _states(3, 160, 3, 4 * N)  # the quadprog test's states: its compiled batch
    _, info = filt(x, u_des, 1.0)
    ok = np.asarray(info.binding[:, 0]) & (np.asarray(info.violation) < 1e-9)
    i = int(np.flatnonzero(ok)[0])  # the speed row binds, the hard QP is feasible
    f = jax.jit(lambda s: filt(s, u_des[i], 1.0)[0])
    jac = np.asarray(jax.jacfwd(f)(jnp.asarray(x[i])))
    scale = np.maximum(np.abs(x[i]), 1.0) * 1e-6
    fd = np.stack(
        [
            (np.asarray(f(x[i] + e)) - np.asarray(f(x[i] - e))) / (2 * e.max())
            for e in np.diag(scale)
        ],
        1,
    )
    np.testing.assert_allclose(jac, fd, rtol=1e-4, atol=1e-6)
    assert np.abs(jac).max() > 1e-3  # the action does depend on the state there


def test_cascade_is_the_members_in_order(filters):
    asif = filters["docking3d-explicit-optimization"]
    simplex = filters["docking3d-explicit-switching"]
    cas = zoo.Cascade((asif, simplex))
    x, u_des = _states(3, N_STATES, 3, 4 * N)  # the ASIF test's states: compiled already
    u1, i1 = asif(x, u_des, 1.0)
    u2, i2 = simplex(x, u1, 1.0)
    u, info = cas(x, u_des, 1.0)
    np.testing.assert_allclose(u, u2, atol=1e-12)
    np.testing.assert_array_equal(info.active, np.asarray(i1.active) | np.asarray(i2.active))
    assert cas.names == tuple(f"0.{k}" for k in asif.names) + tuple(f"1.{k}" for k in simplex.names)
    np.testing.assert_array_equal(info.binding, np.concatenate([i1.binding, i2.binding], 1))
    with pytest.raises(ValueError, match="share one state"):
        zoo.Cascade((asif, filters["docking2d-explicit-optimization"]))
