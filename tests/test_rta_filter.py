"""RTA rows against independent derivatives, the filter's contract (bad input, batching,
hashability) and the SPEC Exp-2 standoff in closed loop on the CW plant."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from benchmarks.harness.rta_instances import quadprog_reference
from benchmarks.harness.standoff import N_RUNS, START, WPS, make_standoff, perturbed
from jaxsat.controllers import WaypointPD
from jaxsat.plants.cw import N_DEFAULT
from jaxsat.rta import RTAFilter, RTAParams, roundabout_bias, rta_rows
from jaxsat.rta.barriers import accel_row, collision_rows, discrete_speed_row, speed_row

P = RTAParams()
N = N_DEFAULT


# ------------------------------------------------------------------------ params validation


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(r_c=-1.0), "r_c"),
        (dict(v_c=0.0), "v_c"),
        (dict(gamma3=0.0), "gamma3"),
        (dict(g1=float("nan")), "g1"),
        (dict(beta=-0.5), "beta"),
        (dict(roundabout="yes"), "roundabout"),
        (dict(mass=float("inf")), "mass"),
    ],
)
def test_params_validation_names_field(kw, field):
    with pytest.raises(ValueError, match=field):
        RTAParams(**kw)


def test_filter_validation_and_hashable():
    with pytest.raises(ValueError, match="qp_iters"):
        RTAFilter(qp_iters=0)
    with pytest.raises(ValueError, match="params"):
        RTAFilter(params=dict(r_c=50.0))
    assert hash(RTAFilter()) == hash(RTAFilter())
    assert RTAParams.pure() == RTAParams(roundabout=False, discrete_speed=False)


# ------------------------------------------------------ rows vs independent derivatives


def _cw_A(n, m):
    """Continuous CW system from the equations of motion (SPEC section 3), independently."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / m])
    return A, B


def _propagate(x, u, t, n=N, m=1.0):
    """Exact CW state after t seconds (t may be negative) under constant u: expm of the
    augmented matrix."""
    A, B = _cw_A(n, m)
    Z = np.zeros((9, 9))
    Z[:6, :6], Z[:6, 6:] = A, B
    return (scipy.linalg.expm(Z * t) @ np.concatenate([x, u]))[:6]


def test_collision_and_speed_rows_match_finite_difference_derivatives():
    rng = np.random.default_rng(3)
    tau = 1e-2
    for _ in range(10):
        own = np.concatenate([rng.uniform(-200, 200, 3), rng.uniform(-4, 4, 3)])
        other = np.concatenate([own[:3] + rng.uniform(-100, 100, 3), rng.uniform(-4, 4, 3)])
        acc_j = rng.uniform(-1, 1, 3)
        u = rng.uniform(-1, 1, 3)
        ts = np.array([-2, -1, 0, 1, 2]) * tau
        xi = np.stack([_propagate(own, u, t) for t in ts])
        rj = other[:3] + np.outer(ts, other[3:]) + 0.5 * np.outer(ts**2, acc_j)
        hb = 0.5 * (np.sum((xi[:, :3] - rj) ** 2, 1) - P.r_c**2)
        # 4th-order central differences
        hd = (hb[0] - 8 * hb[1] + 8 * hb[3] - hb[4]) / (12 * tau)
        hdd = (-hb[0] + 16 * hb[1] - 30 * hb[2] + 16 * hb[3] - hb[4]) / (12 * tau**2)
        want = hdd + (P.g0 + P.g1) * hd + P.g0 * P.g1 * hb[2]
        G, h = collision_rows(
            jnp.asarray(own), jnp.asarray(other[None]), jnp.asarray(acc_j[None]), N, P
        )
        got = float(G[0] @ u - h[0])
        assert abs(got - want) <= 1e-6 * (1 + abs(want)), (got, want)

        b = 0.5 * (P.v_c**2 - np.sum(xi[:, 3:] ** 2, 1))
        bd = (b[0] - 8 * b[1] + 8 * b[3] - b[4]) / (12 * tau)
        Gs, hs = speed_row(jnp.asarray(own), N, P)
        got = float(Gs @ u - hs)
        want = bd + P.g2 * b[2]  # the paper's g2 * bd is a typo: the class-K term acts on b
        assert abs(got - want) <= 1e-7 * (1 + abs(want)), (got, want)


def test_accel_and_discrete_speed_rows():
    rng = np.random.default_rng(4)
    A, B = _cw_A(N, 1.0)
    for _ in range(10):
        own = np.concatenate([rng.uniform(-200, 200, 3), rng.uniform(-4, 4, 3)])
        u = rng.uniform(-1, 1, 3)
        acc_meas = rng.uniform(-1.5, 1.5, 3)
        a = (A @ own)[3:] + u  # f(x) + u/m
        Ga, ha = accel_row(jnp.asarray(own), jnp.asarray(acc_meas), N, P)
        np.testing.assert_allclose(float(Ga @ u - ha), P.a_c**2 - acc_meas @ a, rtol=1e-12)
        # linearised at a1 = a the discrete row is the exact one-step barrier condition
        Gd, hd = discrete_speed_row(jnp.asarray(own), jnp.asarray(a), N, P)
        b0 = 0.5 * (P.v_c**2 - own[3:] @ own[3:])
        v1 = own[3:] + P.dt * a
        b1 = 0.5 * (P.v_c**2 - v1 @ v1)
        np.testing.assert_allclose(float(Gd @ u - hd), (b1 - b0) / P.dt + P.g2 * b0, rtol=1e-10)


def test_rows_layout_and_inert_padding():
    own = jnp.array([100.0, 0, 0, 1, 0, 0])
    others = jnp.zeros((3, 6))
    valid = jnp.array([True, False, False])
    G, h = rta_rows(own, others, jnp.zeros((3, 3)), jnp.zeros(3), N, P, valid=valid)
    assert G.shape == (6, 3) and h.shape == (6,)
    np.testing.assert_array_equal(np.asarray(G[1:3]), 0.0)
    assert np.all(np.asarray(h[1:3]) < 0) and float(h[-1]) < 0 and np.all(np.asarray(G[-1]) == 0)
    Gb, hb = rta_rows(own, others, jnp.zeros((3, 3)), jnp.zeros(3), N, P, include_box=True)
    np.testing.assert_array_equal(np.asarray(Gb[-6:]), np.vstack([np.eye(3), -np.eye(3)]))


def test_roundabout_bias_is_same_handed_and_local():
    chief = jnp.zeros((1, 6))
    b = roundabout_bias(jnp.array([-60.0, 0, 0, 0, 0, 0]), chief, P)
    np.testing.assert_allclose(np.asarray(b), [0, -P.beta, 0], atol=1e-15)  # z x (-x) = -y
    b = roundabout_bias(jnp.array([0.0, -60, 0, 0, 0, 0]), chief, P)
    np.testing.assert_allclose(np.asarray(b), [P.beta, 0, 0], atol=1e-15)  # z x (-y) = +x
    b = roundabout_bias(jnp.array([-120.0, 0, 0, 0, 0, 0]), chief, P)  # beyond 2 r_c
    np.testing.assert_array_equal(np.asarray(b), 0.0)


# ------------------------------------------------------------------------- the filter


@pytest.fixture(scope="module")
def filt_fns():
    return {
        "default": jax.jit(RTAFilter()),
        "pure": jax.jit(RTAFilter(RTAParams.pure())),
    }


def test_free_agents_pass_through(filt_fns):
    rel = jnp.array([[-300.0, 0, 0, 1, 0, 0], [0, 300.0, 0, 0, -1, 0]])
    nom = jnp.array([[0.2, -0.1, 0.3], [-0.5, 0.5, 0.0]])
    for f in filt_fns.values():
        u, info = f(rel, jnp.zeros((2, 3)), nom, N)
        np.testing.assert_allclose(np.asarray(u), np.asarray(nom), atol=1e-12)
        assert not np.any(np.asarray(info.active)) and not np.any(np.asarray(info.fault))
        assert np.all(np.asarray(info.residual) <= 1e-12)


def test_pure_filter_matches_quadprog(filt_fns):
    """Three deputies in conflict: the pure filter's output is the clipped reference QP."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        rel = np.concatenate([rng.uniform(-90, 90, (3, 3)), rng.uniform(-3, 3, (3, 3))], 1)
        acc = rng.uniform(-1, 1, (3, 3))
        nom = rng.uniform(-1, 1, (3, 3))
        u, info = filt_fns["pure"](jnp.asarray(rel), jnp.asarray(acc), jnp.asarray(nom), N)
        others = np.concatenate([rel, np.zeros((1, 6))])
        oacc = np.concatenate([acc, np.zeros((1, 3))])
        for i in range(3):
            valid = np.arange(4) != i
            G, h = rta_rows(
                *map(jnp.asarray, (rel[i], others, oacc, acc[i])),
                N,
                P,
                valid=jnp.asarray(valid),
                include_box=True,
            )
            ref = quadprog_reference(np.asarray(G), np.asarray(h), nom[i], P.gamma3)
            np.testing.assert_allclose(np.asarray(u[i]), np.clip(ref, -1, 1), atol=1e-6)
        assert np.all(np.abs(np.asarray(u)) <= P.f_c)


def test_bad_input_gives_safe_action_and_flag(filt_fns):
    rel = np.array([[-60.0, 5, 0, 2, 0, 0], [0, -70, 0, 0, 2, 0], [80, 80, 0, -1, -1, 0]])
    acc = np.zeros((3, 3))
    nom = np.full((3, 3), 0.5)
    for f in filt_fns.values():
        r, a, n_ = rel.copy(), acc.copy(), nom.copy()
        r[0, 1] = np.nan  # agent 0: unknown own state -> zero thrust
        n_[1, 2] = np.inf  # agent 1: bad nominal -> braking, still filtered
        u, info = f(jnp.asarray(r), jnp.asarray(a), jnp.asarray(n_), N)
        u = np.asarray(u)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= P.f_c)
        assert np.all(np.asarray(info.fault))  # 0 and 1 directly, 2 sees a bad neighbour
        np.testing.assert_array_equal(u[0], 0.0)
        assert u[1] @ rel[1, 3:] < 0 and u[2] @ rel[2, 3:] < 0  # braking
        for leaf in jax.tree_util.tree_leaves(info):
            assert np.all(np.isfinite(np.asarray(leaf)))
        u, info = f(jnp.asarray(rel), jnp.asarray(acc), jnp.asarray(nom), jnp.nan)
        assert np.all(np.asarray(info.fault)) and np.all(np.isfinite(np.asarray(u)))


def test_vmap_over_environments_and_grad(filt_fns):
    E = 3
    rng = np.random.default_rng(6)
    rel = jnp.asarray(
        np.concatenate([rng.uniform(-80, 80, (E, 2, 3)), rng.uniform(-3, 3, (E, 2, 3))], 2)
    )
    nom = jnp.asarray(rng.uniform(-1, 1, (E, 2, 3)))
    f = jax.jit(jax.vmap(RTAFilter(), in_axes=(0, 0, 0, None)))
    u, info = f(rel, jnp.zeros((E, 2, 3)), nom, N)
    assert u.shape == (E, 2, 3) and info.active.shape == (E, 2) and info.slack.shape[:2] == (E, 2)
    for e in range(E):
        ue, _ = filt_fns["default"](rel[e], jnp.zeros((2, 3)), nom[e], N)
        np.testing.assert_allclose(np.asarray(u[e]), np.asarray(ue), atol=1e-12)
    filt = RTAFilter(RTAParams.pure())  # one pass: half the compile time
    g = jax.jit(jax.grad(lambda r: jnp.sum(filt(r, jnp.zeros((2, 3)), nom[0], N)[0] ** 2)))(rel[0])
    assert np.all(np.isfinite(np.asarray(g)))


# ---------------------------------------------------------- closed loop: Exp-2 standoff


def _live(c):
    return (np.asarray(c["reached"]) == 4).all(1) & (np.asarray(c["timeouts"]) == 0).all(1)


def test_nominal_standoff_pure_filter_deadlocks_default_does_not():
    """SPEC section 5 liveness study on the unperturbed standoff (velocity gain 2): the paper's
    pure filter stalls in front of the chief (timeouts) although it keeps every limit; the
    default options (roundabout bias + discrete-time speed row) reach all 8 waypoints."""
    ctrl = WaypointPD(k_v=2.0)
    s, w = jnp.asarray(START[None]), jnp.asarray(WPS[None])
    c_pure = jax.device_get(make_standoff(RTAFilter(RTAParams.pure()), ctrl)(s, w))
    c_def = jax.device_get(make_standoff(RTAFilter(), ctrl)(s, w))
    assert np.asarray(c_pure["timeouts"]).sum() >= 1 and not _live(c_pure)[0]
    assert min(c_pure["sep_c"][0], c_pure["sep_aa"][0]) >= P.r_c - 0.5  # safe, just stuck
    assert _live(c_def)[0]


@pytest.fixture(scope="module", params=[1.0, 2.0], ids=lambda kv: f"k_v={kv:g}")
def runs(request):
    """The perturbed standoff (N_RUNS runs, 1000 s) at velocity gain 1 and 2, filter on / off."""
    s, w = perturbed(N_RUNS)
    ctrl = WaypointPD(k_v=request.param)
    on = jax.device_get(make_standoff(RTAFilter(), ctrl)(s, w))
    off = jax.device_get(make_standoff(None, ctrl)(s, w))
    return on, off, request.param


@pytest.mark.slow
def test_standoff_without_filter_collides(runs):
    _, off, _ = runs
    sep = np.minimum(off["sep_c"], off["sep_aa"])
    assert np.all(sep < P.r_c - 0.5), sep.max()  # every perturbed run violates r_c
    assert np.mean(sep < 20.0) > 0.9


@pytest.mark.slow
def test_standoff_with_filter_keeps_limits_every_step(runs):
    on, _, _ = runs
    assert np.min(on["sep_c"]) >= P.r_c - 0.5, np.min(on["sep_c"])
    assert np.min(on["sep_aa"]) >= P.r_c - 0.5, np.min(on["sep_aa"])
    assert np.max(on["vmax"]) <= P.v_c + 0.05, np.max(on["vmax"])
    assert not np.any(on["fault"]) and np.max(on["res"]) <= 1e-9


@pytest.mark.slow
def test_standoff_liveness_default_options(runs, request):
    """Issue 5 liveness: all 8 waypoints, no 500 s timeout, within the 1000 s horizon.

    Known gap (docs/rta.md, bias sweep): at k_v = 2 the default beta = 0.5 N leaves ~15% of
    the runs stalled in front of the chief; a larger beta that fixes it erodes the speed limit
    margin, so the default stays and this case is a strict xfail (it fails once it passes)."""
    on, _, kv = runs
    if kv >= 2.0:
        request.applymarker(
            pytest.mark.xfail(strict=True, reason="beta = 0.5 N stalls at k_v = 2 (docs/rta.md)")
        )
    assert _live(on).mean() >= 0.99, _live(on).mean()
    assert np.all(np.isfinite(on["t_done"][_live(on)]))
