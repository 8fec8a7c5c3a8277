"""CPS plant (emulated quadrotor-in-the-loop lab, SPEC section 3) and its lab models.

References are independent of the code under test: scipy's ODE integrator for the quadrotor
model, closed forms for the OU process, the Hermite interpolant and the capture statistics,
and the inner (SIM) plant run on its own for the limit cases.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxsat.dynamics.lab_safety import SafetyParams
from jaxsat.dynamics.quadrotor import (
    GustParams,
    LabFrame,
    MocapParams,
    QuadParams,
    hermite_reference,
    lab_to_space,
    ou_step,
    quad_discretize,
    space_to_lab,
)
from jaxsat.plants import CPSPlant, CWPlant

# ------------------------------------------------------------------------------------------
# Lab frame
# ------------------------------------------------------------------------------------------


def test_default_axis_assignment_by_hand():
    """Hill x -> lab short axis (y_L), y -> long axis (x_L), z -> up, scale 1/100."""
    fr = LabFrame()
    rel = jnp.array([[100.0, -250.0, 40.0, 1.0, 2.0, -3.0]])
    lab = np.asarray(space_to_lab(rel, fr.matrix, np.asarray(fr.origin), fr.scale))[0]
    np.testing.assert_allclose(lab, [-2.5, 1.0, 3.4, 0.02, 0.01, -0.03], rtol=0, atol=1e-15)
    assert fr.size[1] < fr.size[0]  # y_L is the short axis


def test_mapping_round_trip():
    """space -> lab -> space: exact for an exactly representable scale, else to rounding."""
    rng = np.random.default_rng(0)
    rel = jnp.asarray(rng.uniform(-700, 700, (1000, 6)))
    for axes, signs in [((1, 0, 2), (1.0, 1.0, 1.0)), ((2, 0, 1), (-1.0, 1.0, -1.0))]:
        fr = LabFrame(axes=axes, signs=signs)
        M = fr.matrix
        # exact: power-of-two scale, zero origin -> every operation is exact in binary
        exact = lab_to_space(space_to_lab(rel, M, np.zeros(3), 2.0**-7), M, np.zeros(3), 2.0**-7)
        np.testing.assert_array_equal(np.asarray(exact), np.asarray(rel))
        # default scale and origin: float64 rounding only (|err| <= a few ulp of the lab value)
        back = lab_to_space(
            space_to_lab(rel, M, np.asarray(fr.origin), fr.scale),
            M,
            np.asarray(fr.origin),
            fr.scale,
        )
        bound = 4 * np.finfo(float).eps * (np.abs(np.asarray(rel)) + 3.0 / fr.scale)
        assert np.all(np.abs(np.asarray(back) - np.asarray(rel)) <= bound)


# ------------------------------------------------------------------------------------------
# Quadrotor model, reference, disturbances
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tau,drag", [(0.07, 0.25), (0.0, 0.25), (0.2, 0.0), (0.0, 0.0)])
def test_quad_discretize_against_ode(tau, drag):
    """One ZOH step vs scipy's integration of p' = v, v' = a - d v + w, a' = (u - a)/tau."""
    h = 0.01
    Ad, Bd = (np.asarray(m) for m in quad_discretize(tau, drag, h))
    rng = np.random.default_rng(1)
    for _ in range(5):
        x0 = rng.normal(size=3)
        u, w = rng.normal(size=2)
        if tau > 0:
            f = lambda t, x, u=u, w=w: [x[1], x[2] - drag * x[1] + w, (u - x[2]) / tau]
            ref = solve_ivp(f, (0, h), x0, rtol=1e-12, atol=1e-14).y[:, -1]
        else:
            f = lambda t, x, u=u, w=w: [x[1], u - drag * x[1] + w]
            ref = np.r_[solve_ivp(f, (0, h), x0[:2], rtol=1e-12, atol=1e-14).y[:, -1], u]
        np.testing.assert_allclose(Ad @ x0 + Bd @ [u, w], ref, rtol=1e-9, atol=1e-13)


def test_hermite_exact_for_constant_acceleration():
    rng = np.random.default_rng(2)
    p0, v0, a = (jnp.asarray(rng.normal(size=3)) for _ in range(3))
    T = 1.3
    p1, v1 = p0 + v0 * T + 0.5 * a * T**2, v0 + a * T
    for tau in np.linspace(0, T, 7):
        p, v = hermite_reference(p0, v0, p1, v1, T, tau)
        np.testing.assert_allclose(p, p0 + v0 * tau + 0.5 * a * tau**2, atol=1e-14)
        np.testing.assert_allclose(v, v0 + a * tau, atol=1e-14)


def test_ou_stationary_variance_and_correlation():
    """Exact OU: variance sigma^2 stays stationary, lag-1 correlation exp(-h/tau)."""
    sigma, tau, h, N, K = np.array([0.02, 0.02, 0.06]), 0.5, 0.01, 20000, 50
    key = jax.random.PRNGKey(3)
    k0, k1 = jax.random.split(key)
    w0 = jnp.asarray(sigma) * jax.random.normal(k0, (N, 3))

    def body(w, xi):
        w1 = ou_step(w, sigma, tau, h, xi)
        return w1, w1

    xi = jax.random.normal(k1, (K, N, 3))
    _, ws = jax.lax.scan(body, w0, xi)
    ws = np.asarray(ws)
    var = ws[-1].var(axis=0)
    np.testing.assert_allclose(var, sigma**2, rtol=5 * np.sqrt(2 / N))
    prev = np.concatenate([np.asarray(w0)[None], ws[:-1]])
    corr = (prev * ws).mean(axis=(0, 1)) / sigma**2
    np.testing.assert_allclose(corr, np.exp(-h / tau), atol=0.02)


# ------------------------------------------------------------------------------------------
# Plant limits
# ------------------------------------------------------------------------------------------

IDEAL = dict(
    quad=QuadParams(thrust_lag=0.0, drag=0.0),
    gust=GustParams(sigma_h=0.0, sigma_v=0.0),
    mocap=MocapParams(noise_std=0.0, latency=0.0),
    velocity_source="ideal",
)
REL0 = jnp.array([[-200.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, -200.0, 30.0, 0.1, 0.0, 0.0]])
GOALS = jnp.array([[300.0, 0.0, 0.0], [0.0, 300.0, 0.0]])


def _pd_thrust(rel):
    """A bounded feedback law flying both deputies to their goals (stand-in controller)."""
    return jnp.clip(0.01 * (GOALS - rel[:, :3]) - 0.5 * rel[:, 3:], -1.0, 1.0)


@functools.partial(jax.jit, static_argnames=("plant", "steps"))
def _closed_loop(plant, steps, key):
    """True-state trajectory (steps, A, 6) of plant under _pd_thrust on its observation."""

    def body(s, k):
        s = plant.step(s, _pd_thrust(plant.observe(s)), k)
        return s, plant.true_state(s)

    k0, k1 = jax.random.split(key)
    s0 = plant.init(REL0, k0)
    return jax.lax.scan(body, s0, jax.random.split(k1, steps))[1]


@pytest.mark.parametrize("ideal_tracking", [True, False])
def test_limit_reproduces_inner_plant(ideal_tracking):
    """Noise, latency, lag, drag and gusts off: CPS == SIM to <= 1 cm after 500 s.

    ideal_tracking=False flies the real PD + feed-forward loop (safety filter off: it would
    rightly separate the two quads, which pass within 0.5 m of each other in the lab).
    """
    inner = CWPlant()
    cps = CPSPlant(
        inner=inner,
        ideal_tracking=ideal_tracking,
        safety=SafetyParams(enabled=False),
        **IDEAL,
    )
    key = jax.random.PRNGKey(4)
    a = np.asarray(_closed_loop(cps, 500, key))
    b = np.asarray(_closed_loop(inner, 500, key))
    assert np.abs(b[-1, :, :3] - GOALS).max() < 15.0  # the reference flight did go somewhere
    assert np.abs(a[..., :3] - b[..., :3]).max() <= 0.01


@pytest.mark.slow
def test_limit_reproduces_j2_plant():
    """Same limit against the SIM plant (two-body + J2), ideal tracking."""
    from jaxsat.plants import J2Plant

    inner = J2Plant()
    cps = CPSPlant(inner=inner, ideal_tracking=True, **IDEAL)
    key = jax.random.PRNGKey(5)
    a = np.asarray(_closed_loop(cps, 500, key))
    b = np.asarray(_closed_loop(inner, 500, key))
    assert np.abs(a[..., :3] - b[..., :3]).max() <= 0.01


def test_mixed_setup_and_couplings():
    """Simulated deputies are untouched; observation coupling leaves the dynamics alone."""
    inner = CWPlant()
    key = jax.random.PRNGKey(6)
    sim = np.asarray(_closed_loop(inner, 30, key))
    mixed = CPSPlant(inner=inner, emulated=(True, False))
    a = np.asarray(_closed_loop(mixed, 30, key))
    np.testing.assert_array_equal(a[:, 1], sim[:, 1])  # agent 2 simulated: bitwise SIM
    assert np.abs(a[:, 0] - sim[:, 0]).max() > 1e-3  # agent 1 carries the lab's errors

    obs_only = CPSPlant(inner=inner, coupling="observation")
    plant_state = obs_only.init(REL0, key)
    plant_state = jax.jit(obs_only.step)(plant_state, jnp.zeros((2, 3)), key)
    truth = np.asarray(obs_only.true_state(plant_state))
    expect = np.asarray(inner.step(inner.init(REL0), jnp.zeros((2, 3))).rel)
    np.testing.assert_array_equal(truth, expect)
    err = np.abs(np.asarray(obs_only.observe(plant_state)) - truth)
    assert 0 < err[:, :3].max() < 5.0  # lab errors of a few cm, amplified by 100


def test_capture_latency_and_velocity_noise():
    """Latency delays the position by whole samples; differencing noise = sqrt(2) s / (W h)."""
    slow = CWPlant(n=1e-12)  # free flight: constant velocity
    lat = CPSPlant(
        inner=slow,
        ideal_tracking=True,
        gust=GustParams(0.0, 0.0),
        mocap=MocapParams(noise_std=0.0, latency=0.02),
    )
    rel0 = jnp.array([[10.0, -20.0, 5.0, 3.0, -1.0, 2.0]])
    s = lat.init(rel0, jax.random.PRNGKey(0))
    s = jax.jit(lat.step)(s, jnp.zeros((1, 3)), jax.random.PRNGKey(1))
    # the capture 20 ms old is what state feedback writes back as "now"
    r0, v0 = np.asarray(rel0)[0, :3], np.asarray(rel0)[0, 3:]
    meas = np.asarray(lat.true_state(s))[0]
    np.testing.assert_allclose(meas[:3], r0 + v0 * (1.0 - 0.02), atol=1e-9)
    np.testing.assert_allclose(meas[3:], v0, atol=1e-9)

    N = 2000
    keys = jax.random.split(jax.random.PRNGKey(2), N)
    for window in (0.01, 1.0):
        p = CPSPlant(
            inner=slow,
            ideal_tracking=True,
            coupling="observation",
            gust=GustParams(0.0, 0.0),
            mocap=MocapParams(feedback_vel_window=window),
        )
        step = jax.vmap(lambda k, p=p: p.step(p.init(rel0, k), jnp.zeros((1, 3)), k).meas[0])
        truth = np.asarray(slow.step(slow.init(rel0), jnp.zeros((1, 3))).rel)[0]
        err = np.asarray(step(keys)) - truth
        sig_p = p.mocap.noise_std / p.frame.scale
        sig_v = np.sqrt(2) * sig_p / (round(window * p.lab_rate) / p.lab_rate)
        np.testing.assert_allclose(err[:, :3].std(axis=0), sig_p, rtol=0.08)
        np.testing.assert_allclose(err[:, 3:].std(axis=0), sig_v, rtol=0.08)


# ------------------------------------------------------------------------------------------
# Lab safety filter: 1,000 random adversarial runs
# ------------------------------------------------------------------------------------------

SAFE_PLANT = CPSPlant(inner=CWPlant())  # default lab: lag, drag, gusts, noise, latency on
N_RUNS, N_QUADS, N_STEPS = 1000, 3, 12


def _random_starts(plant, rng):
    """Lab starts inside the filter's safe set: off the walls, apart, slow (A, 6) per run."""
    fr, sp = plant.frame, plant.safety
    lo = fr.lo + sp.wall_margin + 0.2
    hi = fr.hi - sp.wall_margin - 0.2
    out = np.empty((N_RUNS, N_QUADS, 6))
    for r in range(N_RUNS):
        while True:
            p = rng.uniform(lo, hi, (N_QUADS, 3))
            d = np.linalg.norm(p[:, None] - p[None], axis=-1) + 10 * np.eye(N_QUADS)
            if d.min() > sp.separation + sp.separation_margin + 0.1:
                break
        v = rng.normal(size=(N_QUADS, 3))
        v *= rng.uniform(0, 0.3, (N_QUADS, 1)) / np.linalg.norm(v, axis=-1, keepdims=True)
        out[r] = np.concatenate([p, v], axis=-1)
    return out


@jax.jit
def _safety_runs(rel0, pull, key):
    """Per run: min wall clearance and min quad-quad distance over every lab substep."""
    plant = SAFE_PLANT
    lo, hi = jnp.asarray(plant.frame.lo), jnp.asarray(plant.frame.hi)

    def run(rel0, pull, key):
        k0, k1 = jax.random.split(key)

        def body(s, k):
            ka, kb = jax.random.split(k)
            rel = plant.true_state(s)
            others = (jnp.sum(rel[:, :3], 0, keepdims=True) - rel[:, :3]) / (N_QUADS - 1)
            to = others - rel[:, :3]
            to = to / (jnp.linalg.norm(to, axis=-1, keepdims=True) + 1e-9)
            d = jax.random.normal(ka, (N_QUADS, 3)) + pull * to
            d = d / (jnp.linalg.norm(d, axis=-1, keepdims=True) + 1e-9)
            thrust = 200.0 * d  # 2 m/s^2 in the lab: far beyond what the lab filter allows
            s, lab = plant.step_trace(s, thrust, kb)
            p = lab[..., :3]  # (S, A, 3)
            wall = jnp.minimum((p - lo).min(), (hi - p).min())
            dd = jnp.linalg.norm(p[:, :, None] - p[:, None], axis=-1) + 1e3 * jnp.eye(N_QUADS)
            return s, (wall, dd.min())

        s0 = plant.init(rel0, k0)
        _, (wall, sep) = jax.lax.scan(body, s0, jax.random.split(k1, N_STEPS))
        return wall.min(), sep.min()

    return jax.vmap(run)(rel0, pull, jax.random.split(key, rel0.shape[0]))


def test_lab_safety_filter_random_runs():
    """No quad leaves the lab volume or comes closer than the separation, in 1,000 runs."""
    plant = SAFE_PLANT
    rng = np.random.default_rng(7)
    lab0 = _random_starts(plant, rng)
    fr = plant.frame
    rel0 = np.asarray(lab_to_space(jnp.asarray(lab0), fr.matrix, np.asarray(fr.origin), fr.scale))
    pull = jnp.asarray(rng.uniform(0.0, 3.0, N_RUNS))
    wall, sep = (
        np.asarray(x) for x in _safety_runs(jnp.asarray(rel0), pull, jax.random.PRNGKey(8))
    )
    assert wall.min() > 0.0, f"left the lab volume by {-wall.min():.3f} m"
    assert sep.min() >= plant.safety.separation, f"quads came to {sep.min():.3f} m"
    # the runs are adversarial: the filter boundary (wall margin) is actually reached
    assert wall.min() < plant.safety.wall_margin


# ------------------------------------------------------------------------------------------
# Construction-time validation
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(coupling="both"), "coupling"),
        (dict(lab_rate=150.0), "lab_rate"),  # 1 s step is not a whole number of samples? (ok)
        (dict(lab_rate=0.5), "lab_rate"),
        (dict(emulated=(1, 0)), "emulated"),
        (dict(velocity_source="kalman"), "velocity_source"),
        (dict(mocap=MocapParams(feedback_vel_window=0.001)), "feedback_vel_window"),
    ],
)
def test_validation(kwargs, field):
    if kwargs.get("lab_rate") == 150.0:
        CPSPlant(inner=CWPlant(), **kwargs)  # 150 samples per 1 s step: valid
        with pytest.raises(ValueError, match="lab_rate"):
            CPSPlant(inner=CWPlant(dt=0.5), lab_rate=151.0)
        return
    with pytest.raises(ValueError, match=field):
        CPSPlant(inner=CWPlant(), **kwargs)


@pytest.mark.parametrize(
    "make,field",
    [
        (lambda: LabFrame(axes=(0, 0, 2)), "axes"),
        (lambda: LabFrame(origin=(0.0, 0.0, 7.0)), "origin"),
        (lambda: LabFrame(scale=-1.0), "scale"),
        (lambda: QuadParams(thrust_lag=-0.1), "thrust_lag"),
        (lambda: GustParams(tau=0.0), "tau"),
        (lambda: SafetyParams(brake_accel=5.0), "brake_accel"),
    ],
)
def test_param_validation(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_emulated_length_checked():
    with pytest.raises(ValueError, match="emulated"):
        CPSPlant(inner=CWPlant(), emulated=(True, False, True)).init(REL0, jax.random.PRNGKey(0))
