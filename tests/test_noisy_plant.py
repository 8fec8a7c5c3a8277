"""NoisyPlant: exact pass-through at zero noise, the noise distribution, rewards on the truth."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.dynamics import cw_discretize
from jaxsat.envs import WaypointEnv, WaypointParams
from jaxsat.plants import CWPlant, NoisyPlant

CW = CWPlant(dtype="float64")
N = 20_000


def test_zero_noise_is_the_inner_plant():
    noisy = NoisyPlant(inner=CW)
    rel0 = jnp.asarray([[120.0, -40.0, 10.0, 0.3, -0.1, 0.05]])
    a, b = CW.init(rel0, None), noisy.init(rel0, jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    for k in range(20):
        key, sub = jax.random.split(key)
        u = jnp.asarray([[np.sin(k), np.cos(k), 0.5]])
        a, b = CW.step(a, u), noisy.step(b, u, sub)
        np.testing.assert_array_equal(np.asarray(noisy.true_state(b)), np.asarray(a.rel))
        np.testing.assert_array_equal(np.asarray(noisy.observe(b)), np.asarray(a.rel))
    assert float(noisy.elapsed(b)) == pytest.approx(20.0)


def test_noise_distributions_match_their_stds():
    sig_a, sig_p, sig_v = 0.2, 3.0, 0.4
    noisy = NoisyPlant(inner=CW, accel_std=sig_a, pos_std=sig_p, vel_std=sig_v)
    rel0 = jnp.zeros((1, 6))
    keys = jax.random.split(jax.random.PRNGKey(2), N)

    def one(k):
        k0, k1 = jax.random.split(k)
        s1 = noisy.step(noisy.init(rel0, k0), jnp.zeros((1, 3)), k1)
        return noisy.true_state(s1)[0], noisy.observe(s1)[0] - noisy.true_state(s1)[0]

    truth, err = map(np.asarray, jax.vmap(one)(keys))
    # one held step of acceleration a from rest: state = Gamma (mass a), Gamma the exact ZOH
    _, gamma = cw_discretize(CW.n, CW.dt, CW.mass)
    cov = (gamma * CW.mass * sig_a) @ (gamma * CW.mass * sig_a).T
    np.testing.assert_allclose(truth.std(0), np.sqrt(np.diag(cov)), rtol=0.03)
    np.testing.assert_allclose(err.std(0), [sig_p] * 3 + [sig_v] * 3, rtol=0.03)
    assert np.all(np.abs(err.mean(0)) < 4 * np.array([sig_p] * 3 + [sig_v] * 3) / np.sqrt(N))


def test_env_rewards_and_metrics_use_the_truth():
    """Observation noise changes only the observation: same truth, same reward."""
    p = WaypointParams(dtype="float64")
    clean = WaypointEnv(p)
    noisy = WaypointEnv(p, plant=NoisyPlant(inner=clean.plant, pos_std=50.0, vel_std=2.0))
    start, goal = jnp.asarray([300.0, -200.0, 50.0]), jnp.zeros(3)
    a = clean.reset_to(start, goal, jax.random.PRNGKey(0))
    b = noisy.reset_to(start, goal, jax.random.PRNGKey(0))
    for k in range(30):
        u = jnp.asarray([-1.0, 0.6, -0.2]) * np.cos(0.1 * k)
        a, b = clean.step(a, u), noisy.step(b, u)
        assert float(a.reward) == float(b.reward)
        np.testing.assert_array_equal(
            np.asarray(noisy.plant.true_state(b.pipeline_state.plant)),
            np.asarray(a.pipeline_state.plant.rel),
        )
        assert float(jnp.abs(a.obs - b.obs).max()) > 0
    assert float(a.pipeline_state.delta_v) == float(b.pipeline_state.delta_v)


@pytest.mark.parametrize("field", ["accel_std", "pos_std", "vel_std"])
def test_bad_stds_are_refused(field):
    with pytest.raises(ValueError, match=f"NoisyPlant.{field}"):
        NoisyPlant(**{field: -0.1})
    with pytest.raises(ValueError, match=f"NoisyPlant.{field}"):
        NoisyPlant(**{field: float("nan")})


def test_inner_must_be_a_plant():
    with pytest.raises(ValueError, match="NoisyPlant.inner must be a Plant"):
        NoisyPlant(inner="cw")
