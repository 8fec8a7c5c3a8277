"""The zoo's multi-deputy constraints, latching and the delta-v budget against independent
references: the formulas by hand in numpy, finite differences, scipy's matrix exponential
(each deputy's free drift propagated on its own), quadprog on hand-built rows, and the peer's
latching rule (rta/simplex.py:69-91) written out as a plain Python state machine.

The peer is never imported (benchmarks/rta_parity.py compares against it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import quadprog
import scipy.linalg

from jaxsat.rta import zoo
from jaxsat.rta.zoo.multiagent import deputy_collision, deputy_psm

M, N = 12.0, 0.001027


def _A():
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * N**2, 2 * N, -2 * N, -(N**2)
    return A


def _pairs(seed, n):
    """Joint states of two deputies (n, 12): near each other (0.2..30 m), slow."""
    rng = np.random.default_rng(seed)
    own = np.concatenate([rng.normal(size=(n, 3)) * 50.0, rng.normal(size=(n, 3)) * 0.1], 1)
    d = rng.normal(size=(n, 3))
    d *= (10.0 ** rng.uniform(-0.7, 1.5, n) / np.linalg.norm(d, axis=1))[:, None]
    other = own + np.concatenate([d, rng.normal(size=(n, 3)) * 0.2], 1)
    return np.concatenate([own, other], 1)


def _collision_by_hand(x, R, a_max):
    dp, dv = x[:3] - x[6:9], x[3:6] - x[9:12]
    r = np.linalg.norm(dp)
    s = np.sqrt(4 * a_max * abs(r - R))
    return (s if r >= R else -s) + dp @ dv / r


_EXPM = None


def _psm_by_hand(x, R):
    """min over t = 1..100 s of |e^{At} x_0 - e^{At} x_1| - R, each deputy drifted alone."""
    global _EXPM
    if _EXPM is None:
        _EXPM = np.stack([scipy.linalg.expm(_A() * t)[:3] for t in range(1, 101)])
    return np.min(np.linalg.norm(_EXPM @ x[:6] - _EXPM @ x[6:12], axis=1)) - R


def _docking_by_hand(x):
    """The docking set at the own deputy: rel_vel (bias -1e-4), x/y/z_vel (limit 10 m/s)."""
    r = np.sqrt(x[:3] @ x[:3] + 1e-5)
    v = np.sqrt(x[3:6] @ x[3:6] + 1e-5)
    return [0.2 + 4 * N * r - v - 1e-4, *(100.0 - x[3:6] ** 2)]


def _fd(f, x, eps=1e-6):
    g = np.zeros_like(x)
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = eps
        g[k] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


def test_deputy_constraints_by_hand():
    X = _pairs(0, 12)
    R, a_max = 0.5, 0.03
    c = jnp.asarray(deputy_collision(X, index=1, radius=R, a_max=a_max))
    p = jnp.asarray(deputy_psm(X, index=1, radius=R, n=N, dt=1.0, steps=100))
    neg = 0
    for i, x in enumerate(X):
        assert float(c[i]) == pytest.approx(_collision_by_hand(x, R, a_max), rel=1e-10, abs=1e-12)
        assert float(p[i]) == pytest.approx(_psm_by_hand(x, R), rel=1e-9, abs=1e-9)
        neg += np.linalg.norm(x[:3] - x[6:9]) < R
    assert 0 < neg < len(X)  # both branches of the signed sqrt
    cons = {k.name: k for k in zoo.make("multi-docking3d-explicit-optimization").asif.constraints}
    for name, ref in (
        (
            "deputy_collision_1",
            lambda x: _collision_by_hand(x, R, cons["deputy_collision_1"].params[2][1]),
        ),
        ("deputy_PSM_1", lambda x: _psm_by_hand(x, R)),
    ):
        g = np.asarray(cons[name].grad(jnp.asarray(X[:4])))
        for i in range(4):
            np.testing.assert_allclose(g[i], _fd(ref, X[i]), rtol=2e-4, atol=2e-6)


def _hard_qp(G, b, u_des, u_max=1.0):
    C = np.concatenate([G, np.eye(3), -np.eye(3)]).T
    bb = np.concatenate([b, -u_max * np.ones(3), -u_max * np.ones(3)])
    try:
        return quadprog.solve_qp(np.eye(3), u_des, C, bb, 0)[0]
    except ValueError:
        return None


def test_multi_docking_asif_per_deputy_matches_quadprog():
    """Each deputy's QP on its own view (itself first; the peer's get_agent_state): rows
    (g B) u >= -g f - alpha(h) from finite-difference gradients of the hand formulas."""
    filt = zoo.make("multi-docking3d-explicit-optimization")
    X = _pairs(1, 10).reshape(10, 2, 6)
    rng = np.random.default_rng(2)
    u_des = rng.uniform(-1, 1, (10, 2, 3))
    u, info = filt(X, u_des, 1.0)
    assert u.shape == (10, 2, 3) and info.binding.shape == (10, 2, len(filt.names))
    cons = filt.asif.constraints
    assert [c.name for c in cons] == [
        "rel_vel",
        "x_vel",
        "y_vel",
        "z_vel",
        "deputy_collision_1",
        "deputy_PSM_1",
    ]
    a_max = dict(cons[4].params)["a_max"]
    # the peer's braking bound with the docking defaults (inspection_3d.py:111-115)
    assert a_max == pytest.approx(1 / M - 3 * N**2 * 1e4 - 2 * N * 10.0)
    alphas = [(0, 0.05, 0, 0.005)] + [(0, 0.0005, 0, 0.001)] * 3 + [(0, 0.01, 0, 0.001)] * 2

    def h_all(x):
        return np.array(
            [*_docking_by_hand(x), _collision_by_hand(x, 0.5, a_max), _psm_by_hand(x, 0.5)]
        )

    A2 = scipy.linalg.block_diag(_A(), _A())
    B = np.zeros((12, 3))
    B[3:6] = np.eye(3) / M
    checked = 0
    for i in range(10):
        for a in range(2):
            x = np.concatenate([X[i, a], X[i, 1 - a]])
            hs = h_all(x)
            grads = np.stack([_fd(lambda s, j=j: h_all(s)[j], x) for j in range(len(hs))])
            G, b = [], []
            for h, ref, coefs in zip(hs, grads, alphas, strict=True):
                if h < 0:
                    coefs = tuple(10 * k for k in coefs)
                al = sum(k * h**j for j, k in enumerate(coefs)) + (-0.01 if h < 0 else 0)
                G.append(ref @ B)
                b.append(-(ref @ (A2 @ x)) - al)
            sol = _hard_qp(np.array(G), np.array(b), u_des[i, a])
            if sol is None:
                assert float(info.violation[i, a]) > 1e-6
                continue
            np.testing.assert_allclose(u[i, a], sol, atol=1e-5)
            checked += 1
    assert checked >= 10


def _latched_by_hand(decide, backup, u_des, latch_time, dt):
    """The peer's SimplexModule._filter_control (rta/simplex.py:69-91) as a Python loop."""
    intervening, elapsed, out = False, 0.0, []
    for k in range(len(u_des)):
        latched = False
        if intervening:
            if elapsed >= latch_time:
                elapsed = 0.0
            else:
                elapsed += dt
                latched = True
        if latched:
            out.append(backup[k])
        else:
            intervening = bool(decide[k])
            out.append(backup[k] if intervening else u_des[k])
    return np.array(out)


def test_latched_simplex_holds_the_backup_for_latch_time():
    plain = zoo.make("docking3d-explicit-switching")
    filt = zoo.make("docking3d-latched-switching", latch_time=3.0)
    rng = np.random.default_rng(5)
    T = 40
    x = np.tile([20.0, 0.0, 0.0, -0.3, 0.0, 0.0], (T, 1)) + rng.normal(size=(T, 6)) * [
        1,
        1,
        1,
        0.2,
        0.2,
        0.2,
    ]
    u_des = rng.uniform(-1, 1, (T, 3))
    _, pinfo = plain(x, u_des, 1.0)
    decide = np.asarray(pinfo.active)
    assert 3 < decide.sum() < T - 3
    backup = np.clip(np.asarray(plain.backup(jnp.asarray(x))), -1, 1)
    ref = _latched_by_hand(decide, backup, u_des, 3.0, 1.0)
    step = jax.jit(filt.step, static_argnums=3)
    fs, out, held = filt.init(), [], []
    for k in range(T):
        u, info, fs = step(fs, x[k], u_des[k], 1.0)
        out.append(np.asarray(u))
        held.append(bool(info.binding[-1]))
    np.testing.assert_allclose(np.array(out), ref, atol=1e-12)
    assert any(held) and not all(held)
    with pytest.raises(TypeError, match="init"):
        filt(x, u_des, 1.0)
    # latch_time 0: the stateless Simplex
    f0 = zoo.make("docking3d-latched-switching", latch_time=0.0)
    step0 = jax.jit(f0.step, static_argnums=3)
    fs, out = f0.init(), []
    for k in range(T):
        u, _, fs = step0(fs, x[k], u_des[k], 1.0)
        out.append(np.asarray(u))
    np.testing.assert_allclose(np.array(out), _latched_by_hand(decide, backup, u_des, 0.0, 1.0))


def test_delta_v_budget_switches_and_latches():
    """The budget: switch once the predicted use (one desired step, then n_steps of the
    clipped stop-LQR, exact ZOH by scipy expm) exceeds the limit, and stay switched."""
    limit, n_steps, dt = 1.0, 20, 1.0
    filt = zoo.make("docking3d-delta-v-switching", delta_v_limit=limit, n_steps=n_steps)
    A = _A()
    B = np.zeros((6, 3))
    B[3:] = np.eye(3) / M
    big = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    Phi, Gam = big[:6, :6], big[:6, 6:]
    K = filt.backup.gain()
    x0 = np.array([50.0, 0.0, 0.0, 0.0, 0.05, 0.0])
    u_des = np.array([0.8, -0.6, 0.5])
    step = jax.jit(filt.step, static_argnums=3)
    fs = filt.init()
    x, used, switched_at = x0.copy(), 0.0, None
    for k in range(60):
        # the prediction by hand
        xp, dv = Phi @ x + Gam @ u_des, used + np.abs(u_des).sum() * dt / M
        for _ in range(n_steps):
            ub = np.clip(-K @ np.concatenate([np.zeros(3), xp[3:]]), -1, 1)
            xp, dv = Phi @ xp + Gam @ ub, dv + np.abs(ub).sum() * dt / M
        u, info, fs = step(fs, x, u_des, dt)
        if switched_at is None and dv > limit:
            switched_at = k
        expect_switch = switched_at is not None
        assert bool(info.active) == expect_switch, k
        ref = np.clip(-K @ np.concatenate([np.zeros(3), x[3:]]), -1, 1) if expect_switch else u_des
        np.testing.assert_allclose(u, ref, atol=1e-12)
        used += np.abs(np.asarray(u)).sum() * dt / M
        assert float(fs.used) == pytest.approx(used, rel=1e-12)
        x = Phi @ x + Gam @ np.asarray(u)
    assert switched_at is not None and switched_at > 0


def test_new_members_are_registered_and_checked():
    for name in (
        "docking3d-latched-switching",
        "docking3d-delta-v-switching",
        "multi-docking3d-explicit-optimization",
    ):
        assert name in zoo.names()
    with pytest.raises(ValueError, match="num_deputies must be an int in"):
        zoo.make("multi-docking3d-explicit-optimization", num_deputies=1)
    with pytest.raises(ValueError, match="latch_time must be a finite number >= 0"):
        zoo.make("docking3d-latched-switching", latch_time=-1.0)
    f = zoo.make("multi-docking3d-explicit-optimization", num_deputies=3)
    assert "deputy_PSM_2" in f.names
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 6\)"):
        f(np.zeros((2, 6)), np.zeros((2, 3)), 1.0)


def test_joint_qp_matches_quadprog_on_hand_built_joint_rows():
    """The joint QP over three deputies' thrusts (9 variables): per deputy the docking rows on
    its own thrust, per pair the deputy rows on both (finite-difference gradients of the hand
    formulas), against quadprog; a binding pair row is attributed to both deputies."""
    filt = zoo.make("multi-docking3d-joint-optimization", num_deputies=3)
    a_max = dict(filt.pair[0].params)["a_max"]
    rng = np.random.default_rng(7)
    n = 6
    base = rng.normal(size=(n, 1, 3)) * 20.0
    pos = base + rng.normal(size=(n, 3, 3)) * 0.6
    X = np.concatenate([pos, rng.normal(size=(n, 3, 3)) * 0.15], -1)
    u_des = rng.uniform(-1, 1, (n, 3, 3))
    u, info = filt(X, u_des, 1.0)
    A6 = _A()
    B = np.zeros((6, 3))
    B[3:6] = np.eye(3) / M
    own_alpha = [(0, 0.05, 0, 0.005)] + [(0, 0.0005, 0, 0.001)] * 3
    pair_alpha = (0, 0.01, 0, 0.001)

    def alpha(h, coefs):
        if h < 0:
            coefs = tuple(10 * k for k in coefs)
        return sum(k * h**j for j, k in enumerate(coefs)) + (-0.01 if h < 0 else 0)

    checked = paired = 0
    for e in range(n):
        G, b, pair_rows = [], [], []
        for i in range(3):
            hs = _docking_by_hand(X[e, i])
            for c in range(4):
                g = _fd(lambda s, c=c: _docking_by_hand(s)[c], X[e, i])
                row = np.zeros(9)
                row[3 * i : 3 * i + 3] = g @ B
                G.append(row)
                b.append(-(g @ A6 @ X[e, i]) - alpha(hs[c], own_alpha[c]))
        for i, j in ((0, 1), (0, 2), (1, 2)):
            s = np.concatenate([X[e, i], X[e, j]])
            for f in (
                lambda s: _collision_by_hand(s, 0.5, a_max),
                lambda s: _psm_by_hand(s, 0.5),
            ):
                g = _fd(f, s)
                row = np.zeros(9)
                row[3 * i : 3 * i + 3], row[3 * j : 3 * j + 3] = g[:6] @ B, g[6:] @ B
                G.append(row)
                b.append(-(g[:6] @ A6 @ X[e, i] + g[6:] @ A6 @ X[e, j]) - alpha(f(s), pair_alpha))
                pair_rows.append((len(G) - 1, i, j))
        G, b = np.array(G), np.array(b)
        C = np.concatenate([G, np.eye(9), -np.eye(9)]).T
        bb = np.concatenate([b, -np.ones(9), -np.ones(9)])
        try:
            sol, _, _, _, _, act = quadprog.solve_qp(np.eye(9), u_des[e].reshape(-1), C, bb, 0)
        except ValueError:
            assert float(info.violation[e, 0]) > 1e-6
            continue
        np.testing.assert_allclose(np.asarray(u[e]).reshape(-1), sol, atol=1e-5)
        checked += 1
        act = set(act - 1)
        for r, i, j in pair_rows:
            if r in act:
                k = filt.names.index("deputy_collision" if r % 2 == 0 else "deputy_PSM")
                paired += 1
                assert bool(info.binding[e, i, k]) and bool(info.binding[e, j, k])
    assert checked >= 3 and paired >= 2, (checked, paired)
