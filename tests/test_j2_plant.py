"""J2 plant ("LINCS SIM") against scipy DOP853, conservation laws, the CW plant and timing."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from _orbit_ref import (
    gravity_np,
    hill_axes,
    hill_from_matrix,
    potential_np,
    propagate_ref,
)

from jaxsat.dynamics.cw import cw_matrices
from jaxsat.plants import ChiefOrbit, CWPlant, J2Plant, Timing


def _hill_ref(chief, deputies):
    C, om = hill_axes(chief)
    return hill_from_matrix(chief, C, om, deputies)


def _rollout(plant, n_ticks):
    """jit(scan) of plant.step over n_ticks with thrust (n_ticks, A, 3); per-tick keys."""

    @jax.jit
    def run(state, thrusts, key):
        keys = jax.random.split(key, n_ticks)

        def body(s, xs):
            u, k = xs
            s = plant.step(s, u, k)
            return s, (plant.true_state(s), s.last_dt)

        return jax.lax.scan(body, state, (thrusts, keys))

    return run


@pytest.fixture(scope="module")
def plant():
    return J2Plant()


@pytest.fixture(scope="module")
def hour_run(plant):
    return _rollout(plant, 3600)


# ---------------------------------------------------------------- propagation accuracy


def test_one_hour_against_dop853(plant, hour_run):
    """1 km deputy, thrust off, 1 h at the default 0.1 s substep vs DOP853 (rtol 1e-12)."""
    rel0 = np.array([[400.0, -800.0, 447.2136, 0.05, -0.3, 0.1]])
    s0 = plant.init(rel0)
    assert np.linalg.norm(rel0[0, :3]) == pytest.approx(1000.0, rel=0.02)
    s, _ = hour_run(s0, jnp.zeros((3600, 1, 3)), jax.random.key(0))
    chief0 = np.asarray(s0.chief)
    dep0 = np.asarray(plant.deputies_eci(s0))
    c_ref, d_ref = propagate_ref(chief0, dep0, [(0.0, 3600.0, None)])
    got = np.asarray(plant.true_state(s))
    ref = _hill_ref(c_ref, d_ref)
    assert float(s.t) == pytest.approx(3600.0, abs=1e-9)
    assert np.linalg.norm(got[0, :3] - ref[0, :3]) <= 1e-3
    assert np.linalg.norm(got[0, 3:] - ref[0, 3:]) <= 1e-6
    # the chief itself, absolute ECI
    assert np.linalg.norm(np.asarray(s.chief[:3]) - c_ref[:3]) <= 1e-3
    # and the motion is not trivial: the deputy drifted by kilometres
    assert np.linalg.norm(got[0, :3] - rel0[0, :3]) > 1e3


def test_thrust_rotated_each_stage_against_dop853():
    """Constant Hill thrust on two deputies for 600 s, e = 0.05 chief (frame turns unevenly)."""
    p = J2Plant(orbit=ChiefOrbit(a=7.2e6, e=0.05, inc_deg=97.0, raan_deg=30, argp_deg=40),
                mass=4.0)  # fmt: skip
    rel0 = np.array([[50.0, 100.0, -20.0, 0.0, 0.1, 0.0], [-200.0, 0.0, 80.0, 0.2, 0.0, -0.1]])
    u = np.array([[0.02, -0.05, 0.03], [-0.04, 0.01, 0.02]])
    s0 = p.init(rel0)
    s, _ = _rollout(p, 600)(s0, jnp.broadcast_to(u, (600, 2, 3)), jax.random.key(0))
    c_ref, d_ref = propagate_ref(
        np.asarray(s0.chief), np.asarray(p.deputies_eci(s0)), [(0.0, 600.0, u)], mass=4.0
    )
    got, ref = np.asarray(p.true_state(s)), _hill_ref(c_ref, d_ref)
    assert np.max(np.linalg.norm(got[:, :3] - ref[:, :3], axis=-1)) <= 1e-6
    assert np.max(np.linalg.norm(got[:, 3:] - ref[:, 3:], axis=-1)) <= 1e-8
    # the thrust mattered: without it the deputies end metres away from this
    s_free, _ = _rollout(p, 600)(s0, jnp.zeros((600, 2, 3)), jax.random.key(0))
    assert np.min(np.linalg.norm(np.asarray(p.true_state(s_free))[:, :3] - ref[:, :3], -1)) > 10


# ---------------------------------------------------------------- invariants


def _invariants(states):
    """Specific energy with the J2 potential and h_z for ECI states (..., 6)."""
    r, v = states[..., :3], states[..., 3:]
    energy = 0.5 * np.sum(v * v, axis=-1) + potential_np(r)
    hz = r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]
    return energy, hz


def _one_day_invariants(substep):
    p = J2Plant(timing=Timing(substep=substep), orbit=ChiefOrbit(e=0.01, argp_deg=20.0))
    s0 = p.init(np.array([[300.0, -500.0, 200.0, 0.1, 0.0, -0.2]]))

    @jax.jit
    def run(s):
        return jax.lax.fori_loop(0, 86400, lambda i, s: p.step(s, jnp.zeros((1, 3))), s)

    s1 = run(s0)
    assert float(s1.t) == pytest.approx(86400.0, abs=1e-6)
    e0, h0 = _invariants(np.vstack([np.asarray(s0.chief), np.asarray(p.deputies_eci(s0))]))
    e1, h1 = _invariants(np.vstack([np.asarray(s1.chief), np.asarray(p.deputies_eci(s1))]))
    return np.abs(e1 / e0 - 1), np.abs(h1 / h0 - 1)


def test_energy_and_hz_conserved_one_day():
    """Thrust off, one day (86,400 ticks of 10 substeps), chief e = 0.01 and one deputy."""
    de, dh = _one_day_invariants(0.1)
    assert de.max() <= 1e-9 and dh.max() <= 1e-9


# ---------------------------------------------------------------- against the CW plant


def _cw_first_order_prediction(x0, n, t_end, accel_pert):
    """Response of CW to a small extra acceleration a(x_cw(s)): int_0^t Phi(t-s) B a ds."""
    A, B = cw_matrices(n, 1.0)
    m = 2000
    s = np.linspace(0.0, t_end, m + 1)
    step = scipy.linalg.expm(A * (t_end / m))
    phis = [np.eye(6)]
    for _ in range(m):
        phis.append(step @ phis[-1])  # Phi(s_k) = expm(A ds)^k
    xs = np.array([P @ x0 for P in phis])
    integrand = np.array([phis[m - k] @ B @ accel_pert(xs[k]) for k in range(m + 1)])
    w = np.ones_like(s)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0  # Simpson
    return (s[1] - s[0]) / 3.0 * (w @ integrand), xs[-1]


def test_two_body_plant_vs_cw_matches_second_order_theory():
    """J2 = 0, 300 m, 500 s: the plants differ by the CW-neglected second-order gravity terms.

    Circular Kepler chief: the Hill frame turns uniformly at n, so the only CW approximation is
    the linearised gravity; its remainder is ~3 n^2 rho^2 / r0 ~ 5e-8 m/s^2 -> ~mm over 500 s.
    First-order perturbation theory through the CW transition matrix predicts it; the remaining
    terms are O(rho/r0) ~ 1e-4 smaller.
    """
    p = J2Plant(j2=0.0)
    n, r0 = p.n, p.orbit.a
    x0 = np.array([120.0, 250.0, -110.0, 0.0, 0.0, 0.0])
    assert np.linalg.norm(x0[:3]) == pytest.approx(300.0, rel=0.01)
    s, _ = _rollout(p, 500)(p.init(x0[None]), jnp.zeros((500, 1, 3)), jax.random.key(0))
    cw = CWPlant(n=n)
    sc = jax.lax.fori_loop(0, 500, lambda i, s: cw.step(s, jnp.zeros((1, 3))), cw.init(x0[None]))
    diff = np.asarray(p.true_state(s) - cw.true_state(sc))[0]

    def second_order(x):  # exact relative gravity in Hill minus its CW linearisation
        R = np.array([r0, 0.0, 0.0])
        exact = gravity_np(R + x[:3], j2=0.0) - gravity_np(R, j2=0.0)
        return exact - np.array([2 * n * n * x[0], -n * n * x[1], -n * n * x[2]])

    pred, _ = _cw_first_order_prediction(x0, n, 500.0, second_order)
    assert 1e-3 < np.linalg.norm(diff[:3]) < 0.05  # millimetres to centimetres
    assert np.linalg.norm(diff[:3] - pred[:3]) <= 0.01 * np.linalg.norm(pred[:3])
    assert np.linalg.norm(diff[3:] - pred[3:]) <= 0.01 * np.linalg.norm(pred[3:])


def test_j2_plant_vs_cw_well_under_a_metre():
    """J2 on, 300 m, 500 s. Theory: differential J2 |grad a_J2| rho ~ 6 J2 (R_E/r0)^2 n^2 rho
    ~ 2e-6 m/s^2 and the J2-perturbed frame rate (|omega|/n - 1 ~ J2 (R_E/r0)^2 ~ 1e-3, acting
    on the ~3 n^2 rho CW terms) give ~0.5 * 2e-6 * 500^2 ~ 0.25 m; second-order terms add mm.
    So the plants must differ by more than the two-body-only difference and well under 1 m."""
    x0s = np.array(
        [
            [300.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 300.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 300.0, 0.0, 0.0, 0.0],
            [120.0, 250.0, -110.0, 0.0, 0.0, 0.0],
        ]
    )
    n = J2Plant().n
    cw = CWPlant(n=n)
    sc = jax.lax.fori_loop(0, 500, lambda i, s: cw.step(s, jnp.zeros((4, 3))), cw.init(x0s))
    out = {}
    for j2 in (0.0, None):
        p = J2Plant() if j2 is None else J2Plant(j2=j2)
        s, _ = _rollout(p, 500)(p.init(x0s), jnp.zeros((500, 4, 3)), jax.random.key(0))
        out[j2] = np.linalg.norm(np.asarray(p.true_state(s) - cw.true_state(sc))[:, :3], axis=-1)
    assert np.all(out[None] < 0.5)
    assert np.all(out[0.0] < 0.02)
    assert np.max(out[None]) > 0.05  # J2 is really in the dynamics


# ---------------------------------------------------------------- timing


def test_synchronous_timing_reproduces_single_rk4_step_exactly():
    """substep = period, no jitter/latency: one tick == one synchronous RK4 step of the period."""
    rel0 = np.array([[100.0, 50.0, -30.0, 0.1, -0.2, 0.05]])
    u = jnp.array([[0.3, -0.2, 0.1]])
    for period, substep in ((1.0, 1.0), (2.0, 0.5)):
        p = J2Plant(timing=Timing(substep=substep, period=period))
        s0 = p.init(rel0)
        nsub = round(period / substep)
        timed = jax.jit(p.step)(s0, u, None)
        sync = jax.jit(p.advance, static_argnums=3)(s0, u, period / nsub, nsub)
        assert np.array_equal(np.asarray(timed.chief), np.asarray(sync.chief))
        assert np.array_equal(np.asarray(timed.d_eci), np.asarray(sync.d_eci))
        assert float(timed.t) == period and float(timed.last_dt) == period
        np.testing.assert_allclose(timed.last_dv, [period * np.linalg.norm(u)], rtol=1e-15)


def test_single_rk4_step_matches_numpy_rk4():
    """The synchronous step itself against a numpy RK4 on absolute ECI states."""
    p = J2Plant(timing=Timing(substep=1.0, period=1.0))
    s0 = p.init(np.array([[100.0, 50.0, -30.0, 0.1, -0.2, 0.05]]))
    u = np.array([[0.3, -0.2, 0.1]])
    s1 = p.step(s0, jnp.asarray(u))
    from _orbit_ref import rhs_abs

    y = np.concatenate([np.asarray(s0.chief), np.asarray(p.deputies_eci(s0)).ravel()])
    f = lambda y: rhs_abs(0.0, y, 1, lambda t: u, 1.0)
    k1 = f(y)
    k2 = f(y + 0.5 * k1)
    k3 = f(y + 0.5 * k2)
    k4 = f(y + k3)
    y1 = (y + (k1 + 2 * k2 + 2 * k3 + k4) / 6).reshape(2, 6)
    ref = _hill_ref(y1[0], y1[1:])
    got = np.asarray(p.true_state(s1))
    assert np.max(np.abs(got[:, :3] - ref[:, :3])) < 1e-8
    assert np.max(np.abs(got[:, 3:] - ref[:, 3:])) < 1e-11


@pytest.mark.parametrize("latency", [0.3, 0.25])
def test_latency_shifts_thrust_onset_by_exactly_the_latency(latency):
    """Two ticks: u1 from t = L, u2 from t = 1 + L (u1 held until then) vs DOP853 with exactly
    those switch times; onsets 0.05 s off are visibly wrong (~mm), the true one matches to ~nm."""
    p = J2Plant(timing=Timing(substep=0.1, period=1.0, latency=latency))
    rel0 = np.array([[200.0, -100.0, 50.0, 0.0, 0.0, 0.0]])
    u1, u2 = np.array([[0.5, -0.3, 0.2]]), np.array([[-0.4, 0.6, 0.1]])
    s0 = p.init(rel0)
    s2 = jax.jit(lambda s: p.step(p.step(s, jnp.asarray(u1)), jnp.asarray(u2)))(s0)
    got = np.asarray(p.true_state(s2))[0]
    c0, d0 = np.asarray(s0.chief), np.asarray(p.deputies_eci(s0))

    def ref(onset):
        segs = [(0.0, onset, None), (onset, 1.0 + onset, u1), (1.0 + onset, 2.0, u2)]
        return _hill_ref(*propagate_ref(c0, d0, segs))[0]

    assert np.linalg.norm(got[:3] - ref(latency)[:3]) < 1e-7
    assert np.linalg.norm(got[3:] - ref(latency)[3:]) < 1e-9
    for wrong in (latency - 0.05, latency + 0.05):
        assert np.linalg.norm(got[:3] - ref(wrong)[:3]) > 1e-3
    # delta-v: u held through the latency then the new one
    expect = np.linalg.norm(u1) * latency + np.linalg.norm(u2) * (1.0 - latency)
    np.testing.assert_allclose(np.asarray(s2.last_dv), [expect], rtol=1e-14)


def test_jitter_draws_seeded_durations_and_integrates_them():
    timing = Timing(substep=0.1, period=1.0, jitter=0.2, latency=0.1)
    p = J2Plant(timing=timing)
    rel0 = np.array([[200.0, -100.0, 50.0, 0.0, 0.1, 0.0]])
    s0 = p.init(rel0)
    run = _rollout(p, 50)
    u = jnp.full((50, 1, 3), 0.1)
    s_a, (_, dts_a) = run(s0, u, jax.random.key(1))
    s_b, (_, dts_b) = run(s0, u, jax.random.key(1))
    _, (_, dts_c) = run(s0, u, jax.random.key(2))
    dts_a = np.asarray(dts_a)
    assert np.array_equal(dts_a, np.asarray(dts_b))  # seeded
    assert not np.array_equal(dts_a, np.asarray(dts_c))
    assert np.all((dts_a >= 0.8) & (dts_a <= 1.2)) and dts_a.std() > 0.05
    assert float(s_a.t) == pytest.approx(dts_a.sum(), rel=1e-14)
    # one jittered tick against DOP853 over the drawn duration (previous thrust: zero)
    key = jax.random.key(7)
    s1 = p.step(s0, jnp.array([[0.2, 0.1, -0.1]]), key)
    T = float(s1.last_dt)
    assert T != 1.0
    c_ref, d_ref = propagate_ref(
        np.asarray(s0.chief),
        np.asarray(p.deputies_eci(s0)),
        [(0.0, 0.1, None), (0.1, T, np.array([[0.2, 0.1, -0.1]]))],
    )
    got = np.asarray(p.true_state(s1))[0]
    assert np.linalg.norm(got[:3] - _hill_ref(c_ref, d_ref)[0, :3]) < 1e-7
    with pytest.raises(ValueError, match="key"):
        p.step(s0, jnp.zeros((1, 3)), None)


def test_timing_substep_counts():
    assert (Timing().n_hold, Timing().n_new) == (0, 10)
    t = Timing(substep=0.1, period=1.0, jitter=0.05, latency=0.25)
    assert (t.n_hold, t.n_new) == (3, 8)
    assert (Timing(substep=1.0).n_hold, Timing(substep=1.0).n_new) == (0, 1)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(substep=0.0), "substep"),
        (dict(substep=2.0), "substep"),
        (dict(period=-1.0), "period"),
        (dict(jitter=-0.1), "jitter"),
        (dict(jitter=1.0), "jitter"),
        (dict(latency=-0.1), "latency"),
        (dict(latency=0.95, jitter=0.1), "latency"),
        (dict(period=float("nan")), "period"),
    ],
)
def test_timing_validation(kwargs, field):
    with pytest.raises(ValueError, match=f"Timing.{field}"):
        Timing(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(a=-1.0), "a"),
        (dict(e=1.0), "e"),
        (dict(e=-0.1), "e"),
        (dict(inc_deg=181.0), "inc_deg"),
        (dict(raan_deg=400.0), "raan_deg"),
        (dict(argp_deg=float("inf")), "argp_deg"),
        (dict(nu_deg=-361.0), "nu_deg"),
        (dict(a=6.0e6), "perigee"),
        (dict(a=7.0e6, e=0.1), "perigee"),
    ],
)
def test_orbit_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ChiefOrbit(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [(dict(mass=0.0), "mass"), (dict(j2=-1e-3), "j2"), (dict(mu=-1.0), "mu"),
     (dict(orbit=None), "orbit"), (dict(timing=1.0), "timing")],
)  # fmt: skip
def test_plant_validation(kwargs, field):
    with pytest.raises(ValueError, match=f"J2Plant.{field}"):
        J2Plant(**kwargs)


# ---------------------------------------------------------------- interface


def test_interface_defaults_and_state_feedback(plant):
    assert plant.dt == 1.0 and plant.mass == 1.0
    assert plant.n == pytest.approx(1.1068e-3, rel=1e-4)
    assert plant.n == CWPlant().n  # same Earth model and orbit as the training plant
    chief = np.asarray(plant.orbit.eci_state())
    assert np.linalg.norm(chief[:3]) == pytest.approx(6378136.3 + 500e3, rel=1e-15)
    h = np.cross(chief[:3], chief[3:])
    assert math.degrees(math.acos(h[2] / np.linalg.norm(h))) == pytest.approx(51.6, abs=1e-9)

    rel0 = np.array([[10.0, 20.0, 30.0, 0.1, 0.2, 0.3], [-5.0, 0.0, 2.0, 0.0, 0.0, 0.0]])
    s = plant.init(rel0)
    np.testing.assert_allclose(plant.observe(s), rel0, atol=1e-12)
    s = plant.step(s, jnp.zeros((2, 3)))
    new = np.array([[1.0, 2.0, 3.0, 0.0, 0.0, 0.0], [4.0, 5.0, 6.0, 0.01, 0.0, 0.0]])
    s2 = plant.with_true_state(s, new)
    np.testing.assert_allclose(plant.true_state(s2), new, atol=1e-12)
    assert np.array_equal(np.asarray(s2.chief), np.asarray(s.chief)) and float(s2.t) == 1.0
    assert float(plant.elapsed(s2)) == 1.0 and float(plant.last_duration(s2)) == 1.0


def test_vmap_over_environments(plant):
    """A batch of environments, each with its own chief, deputies and key."""
    B = 3
    rel0 = jnp.asarray(np.random.default_rng(0).normal(0, 100, (B, 2, 6)))
    s = jax.vmap(plant.init)(rel0)
    step = jax.jit(jax.vmap(plant.step))
    s = step(s, jnp.ones((B, 2, 3)) * 0.1, jax.random.split(jax.random.key(0), B))
    assert s.chief.shape == (B, 6) and s.d_eci.shape == (B, 2, 6) and s.t.shape == (B,)
    obs = jax.vmap(plant.observe)(s)
    assert obs.shape == (B, 2, 6) and obs.dtype == jnp.float64
    single = plant.step(plant.init(rel0[1]), jnp.ones((2, 3)) * 0.1)
    np.testing.assert_allclose(obs[1], plant.observe(single), atol=1e-9)
