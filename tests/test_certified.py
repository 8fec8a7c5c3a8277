"""Certified continuous-time limits (Plant.envelope's *_cert fields) against dense references
written apart from the plants: the CW ZOH solution from scipy's expm at 1000 points per tick,
the J2 ODE from scipy's solve_ivp (DOP853, rtol 1e-10) on both half-intervals of an RK4
substep, and the quadrotor lab substep from expm. On random ticks, near-grazing passes among
them: certified minimum <= true minimum <= sampled minimum, true peak speed <= certified;
and on ordinary ticks the certificate is within 1 mm (1 mm/s) of the samples.

SLACK: the dense references' own error allowance (1e-7 m, m/s: DOP853 at rtol 1e-10 on
offsets of <= 200 m; float64 expm); nothing else is allowed between the bound and the truth.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpy.polynomial.polynomial as P
import pytest
import scipy.linalg
from _orbit_ref import gravity_np, hill_axes
from scipy.integrate import solve_ivp

from jaxsat.dynamics.quadrotor import quad_discretize, quad_step
from jaxsat.plants.base import envelope_of, interval_bounds
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.j2 import J2Plant
from jaxsat.plants.registry import make_plant

SLACK = 1e-7
TIGHT = 1e-3  # m, m/s


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ticks(rng, n, T, A=2):
    """n random starts of A agents (n, A, 6) and thrusts (n, A, 3) N; the first half pass
    near the chief (agent 0) and near each other (agent 1) at a random time in (0, T)."""
    v = _unit(rng, n * A).reshape(n, A, 3) * rng.uniform(0.5, 3.0, (n, A, 1))
    p = _unit(rng, n * A).reshape(n, A, 3) * rng.uniform(50.0, 150.0, (n, A, 1))
    g = n // 2
    tc = rng.uniform(0.05, 0.95, (g, 1)) * T
    q = np.cross(v[:g, 0], _unit(rng, g))
    q *= rng.uniform(50.0, 52.0, (g, 1)) / np.linalg.norm(q, axis=-1, keepdims=True)
    p[:g, 0] = q - v[:g, 0] * tc  # closest approach to the chief inside the tick
    dv = v[:g, 1] - v[:g, 0]
    q2 = np.cross(dv, _unit(rng, g))
    q2 *= rng.uniform(50.0, 52.0, (g, 1)) / np.linalg.norm(q2, axis=-1, keepdims=True)
    p[:g, 1] = p[:g, 0] + q2 - dv * tc  # and to each other
    u = rng.uniform(-1.0, 1.0, (n, A, 3))
    return np.concatenate([p, v], -1), u, g


def _extremes(pos, vel):
    """Dense (K, A, 3) samples -> (min pair distance, min |p| (A,), max |v| (A,))."""
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    A = pos.shape[1]
    d[:, np.arange(A), np.arange(A)] = np.inf
    return d.min(), np.linalg.norm(pos, axis=-1).min(0), np.linalg.norm(vel, axis=-1).max(0)


def _check(env, true, grazing):
    """certified <= true <= sampled (minima), sampled <= true <= certified (speed)."""
    sep, chief, speed = true
    e = {k: np.asarray(getattr(env, k)) for k in env.__dataclass_fields__}
    assert e["min_sep_cert"] <= sep + SLACK and sep <= e["min_sep"] + SLACK
    assert np.all(e["min_chief_cert"] <= chief + SLACK) and np.all(chief <= e["min_chief"] + SLACK)
    assert np.all(e["max_speed"] <= speed + SLACK) and np.all(speed <= e["max_speed_cert"] + SLACK)
    if not grazing:
        assert e["min_sep"] - e["min_sep_cert"] < TIGHT
        assert np.all(e["min_chief"] - e["min_chief_cert"] < TIGHT)
        assert np.all(e["max_speed_cert"] - e["max_speed"] < TIGHT)
    return e


def test_cw_certificate_holds_against_the_dense_zoh_solution():
    plant = CWPlant()
    n = plant.n
    M = np.zeros((9, 9))
    M[:3, 3:6] = np.eye(3)
    M[3, 0], M[3, 4], M[4, 3], M[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    M[3:6, 6:] = np.eye(3) / plant.mass
    E = np.stack([scipy.linalg.expm(M * t) for t in np.linspace(0.0, plant.dt, 1001)])
    rng = np.random.default_rng(0)
    x0, u, g = _ticks(rng, 64, plant.dt)
    env_fn = jax.jit(
        jax.vmap(lambda x, f: plant.envelope(plant.init(x), f, plant.step(plant.init(x), f)))
    )
    envs = env_fn(jnp.asarray(x0), jnp.asarray(u))
    gaps = []
    for i in range(len(x0)):
        z = np.concatenate([x0[i], u[i]], -1)  # (A, 9)
        dense = np.einsum("kij,aj->kai", E, z)[..., :6]
        e = _check(
            jax.tree.map(lambda a, i=i: a[i], envs),
            _extremes(dense[..., :3], dense[..., 3:]),
            i < g,
        )
        gaps.append(e["min_chief"] - e["min_chief_cert"])
    assert np.max(gaps) > 0  # the certificate is a bound, not the samples


def _rhs_rel(t, y, A, u_hill, mass):
    """Chief absolute + deputy ECI offsets, gravity differences from the independent reference."""
    Y = y.reshape(A + 1, 6)
    c, d = Y[0], Y[1:]
    dY = np.empty_like(Y)
    dY[:, :3] = Y[:, 3:]
    gc = gravity_np(c[:3])
    dY[0, 3:] = gc
    C, _ = hill_axes(c)
    dY[1:, 3:] = gravity_np(c[:3] + d[:, :3]) - gc + u_hill @ C / mass
    return dY.ravel()


def _dense_j2(chief, d, u, span, mass):
    """Dense (500 points) Hill extremes along the exact flow from (chief, d) over span."""
    A = d.shape[0]
    y0 = np.concatenate([chief, d.ravel()])
    sol = solve_ivp(
        _rhs_rel, span, y0, method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True,
        args=(A, u, mass),
    )  # fmt: skip
    assert sol.success
    Y = sol.sol(np.linspace(*span, 500)).T.reshape(-1, A + 1, 6)
    pos, vel = Y[:, 1:, :3], np.empty((len(Y), A, 3))
    for k, yk in enumerate(Y):
        _, om = hill_axes(yk[0])
        vel[k] = yk[1:, 3:] - np.cross(om, yk[1:, :3])  # |C (.)| = |.|
    return pos, vel


def test_j2_certificate_holds_against_solve_ivp_from_each_rk4_node():
    """One RK4 substep of h s: the certificate covers the exact flow from each node over the
    half substep on its side (the RK4 nodes are the plant's samples)."""
    plant = J2Plant()
    h = 0.1
    rng = np.random.default_rng(1)
    x0, u, g = _ticks(rng, 16, h)

    def sub(x, f):
        s = plant.init(x)
        s = s.replace(env=envelope_of(plant.true_state(s)))
        return s, plant.advance(s, f, h, 1)

    s0, s1 = jax.jit(jax.vmap(sub))(jnp.asarray(x0), jnp.asarray(u))
    for i in range(len(x0)):
        a = [np.asarray(v[i]) for v in (s0.chief, s0.d_eci, s1.chief, s1.d_eci)]
        p0, v0 = _dense_j2(a[0], a[1], u[i], (0.0, h / 2), plant.mass)
        p1, v1 = _dense_j2(a[2], a[3], u[i], (0.0, -h / 2), plant.mass)
        true = _extremes(np.concatenate([p0, p1]), np.concatenate([v0, v1]))
        _check(jax.tree.map(lambda v, i=i: v[i], s1.env), true, i < g)


def _cubic(cf, t, m):
    """m-th derivative at t of the per-axis cubic sum_i cf[:, i] t^i -> (3,)."""
    return P.polyval(t, P.polyder(cf.T, m))


def test_cps_lab_substep_certificate_holds_against_expm():
    """Emulated quadrotors over one lab substep (exact ZOH of lag, drag and a held gust) and a
    simulated deputy on its cubic Hermite reference, against dense closed forms."""
    plant = make_plant("cps", emulated=(True, True, False))
    qp, fr = plant.quad, plant.frame
    h, lag, c = plant.h, qp.thrust_lag, qp.drag
    Ad, Bd = quad_discretize(lag, c, h)
    # per axis (p, v, a, u, w): p' = v, v' = a - c v + w, a' = (u - a)/lag
    M = np.zeros((5, 5))
    M[0, 1], M[1, 1], M[1, 2], M[1, 4], M[2, 2], M[2, 3] = 1, -c, 1, 1, -1 / lag, 1 / lag
    taus = np.linspace(0.0, h, 1001)
    E = np.stack([scipy.linalg.expm(M * t) for t in taus])
    o, k = np.asarray(fr.origin), 1.0 / fr.scale
    rng = np.random.default_rng(2)
    mask = jnp.asarray([True, True, False])
    f = jax.jit(plant._lab_interval)
    for trial in range(24):
        x = np.zeros((3, 3, 3))
        x[..., 0] = o + _unit(rng, 3) * rng.uniform(0.5, 1.5, (3, 1))
        x[..., 1] = _unit(rng, 3) * rng.uniform(0.0, 0.03, (3, 1))
        x[..., 2] = rng.normal(0, 0.3, (3, 3))
        if trial % 2:  # the two quadrotors pass closest to each other mid-substep
            dv = x[1, :, 1] - x[0, :, 1]
            q = np.cross(dv, _unit(rng, 1)[0])
            x[1, :, 0] = x[0, :, 0] + 0.5 * q / np.linalg.norm(q) - dv * h / 2
        u = rng.uniform(-3.0, 3.0, (3, 3))
        w = rng.normal(0, 0.12, (3, 3))
        x_new = np.asarray(quad_step(jnp.asarray(x), jnp.asarray(u), jnp.asarray(w), Ad, Bd))
        # the reference of the simulated deputy: a cubic p(t) = sum c_i t^i (independent)
        cf = rng.normal(0, 1, (3, 4)) * np.array([0.5, 0.02, 0.01, 0.005])  # (3 axes, 4)
        cf[:, 0] += o
        t0 = rng.uniform(0, 0.9)
        ref1 = [np.tile(_cubic(cf, t, m), (3, 1)) for t in (t0, t0 + h) for m in (0, 1, 2)]
        ref = (*ref1[:3], *ref1[3:], np.tile(6 * cf[:, 3], (3, 1)))
        sep, chief, speed = f(
            jnp.asarray(x), jnp.asarray(x_new), jnp.asarray(u), jnp.asarray(w),
            tuple(map(jnp.asarray, ref)), jnp.asarray(h), mask,
        )  # fmt: skip
        z = np.concatenate([x, u[..., None], w[..., None]], -1)  # (A, axes, 5)
        dense = np.einsum("kij,abj->kabi", E, z)  # (K, A, axes, 5)
        pos, vel = dense[..., 0].copy(), dense[..., 1].copy()
        pos[:, 2] = np.stack([_cubic(cf, t0 + t, 0) for t in taus])
        vel[:, 2] = np.stack([_cubic(cf, t0 + t, 1) for t in taus])
        ts, tc, tv = _extremes((pos - o) * k, vel * k)
        assert float(sep) <= ts + SLACK
        assert np.all(np.asarray(chief) <= tc + SLACK)
        assert np.all(tv <= np.asarray(speed) + SLACK)


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_no_bound_no_certificate(bad):
    """A non-finite acceleration bound certifies nothing (-inf / inf), never a number."""
    x = jnp.asarray([[60.0, 0, 0, 0, 1, 0], [-60.0, 0, 0, 0, -1, 0]])
    a = jnp.zeros((2, 3))
    one = jnp.ones(2)
    sep, chief, speed = interval_bounds(x, a, x, a, 0.1, one, one, one * bad, one)
    assert float(sep) == -np.inf and np.all(np.asarray(chief) == -np.inf)
    assert np.all(np.isfinite(np.asarray(speed)))  # the jerk bound J is finite
