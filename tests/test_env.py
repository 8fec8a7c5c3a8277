"""WaypointEnv against SPEC section 4, written from the formulas (scipy expm for the dynamics)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxsat.envs import WaypointEnv, WaypointParams, wrap_for_training
from jaxsat.plants import CWPlant
from jaxsat.rollout import episode_summaries, rollout_episodes

P = WaypointParams()


def _expm_step(x, u, n=P.n, dt=P.dt, m=P.mass):
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    M = np.zeros((9, 9))
    M[:6, :6] = A * dt
    M[3:6, 6:] = np.eye(3) / m * dt
    E = scipy.linalg.expm(M)
    return E[:6, :6] @ x + E[:6, 6:] @ u


def _spec_reward(prev, new, goal, p=P):
    e = np.linalg.norm(new[:3] - goal)
    e_prev = np.linalg.norm(prev[:3] - goal)
    v = new[3:]
    fast = np.linalg.norm(v) > min(p.eta * p.sigma * e, p.speed_cap)
    r = p.alpha / (e + 1) + p.beta * (e_prev - e) - p.nu * np.abs(v).sum() * fast
    return r + p.success_bonus * (e < p.success_radius) - p.step_cost


def _state_at(env, start, goal, vel):
    s = env.reset_to(jnp.asarray(start), jnp.asarray(goal), jax.random.PRNGKey(0))
    es = s.pipeline_state
    rel = jnp.concatenate([jnp.asarray(start, jnp.float32), jnp.asarray(vel, jnp.float32)])[None]
    return s.replace(pipeline_state=es.replace(plant=es.plant.replace(rel=rel)))


def test_observation_and_reset_velocity(waypoint_env):
    start, goal = np.array([100.0, -50.0, 20.0]), np.array([-30.0, 40.0, 5.0])
    s = waypoint_env.reset_to(start, goal, jax.random.PRNGKey(1))
    np.testing.assert_allclose(
        np.asarray(s.obs), np.r_[(start - goal) / 1000.0, 0, 0, 0], rtol=1e-6
    )
    assert s.obs.dtype == jnp.float32


@pytest.mark.parametrize(
    "case", ["slow-no-penalty", "fast-penalised", "capped-penalised", "under-cap"]
)
def test_reward_both_speed_branches(waypoint_env, env_fns, case):
    _, step = env_fns
    far = case in ("capped-penalised", "under-cap")
    start, goal = np.array([1000.0 if far else 150.0, 0.0, 0.0]), np.zeros(3)
    # eta*sigma*|e| ~ 0.13*0.308*150 ~ 6 m/s: 2 m/s is below the limit, 15 m/s above. At
    # 1000 m the distance limit is ~40 m/s and the 8 m/s cap decides: 9 m/s is penalised.
    vel = {
        "slow-no-penalty": [-2.0, 0.5, 0.0],
        "fast-penalised": [-15.0, 3.0, -1.0],
        "capped-penalised": [-9.0, 0.0, 0.0],
        "under-cap": [-6.0, 0.0, 0.0],
    }[case]
    vel = np.array(vel)
    fast = case in ("fast-penalised", "capped-penalised")
    s = _state_at(waypoint_env, start, goal, vel)
    u = np.array([0.3, -2.0, 0.7])  # the -2 is clipped to -1
    s2 = step(s, jnp.asarray(u, jnp.float32))
    x_new = _expm_step(np.r_[start, vel], np.clip(u, -1, 1) * P.f_c)
    np.testing.assert_allclose(
        np.asarray(s2.pipeline_state.plant.rel[0]), x_new, rtol=2e-6, atol=1e-4
    )
    ref = _spec_reward(np.r_[start, vel], x_new, goal)
    limit = min(P.eta * P.sigma * np.linalg.norm(x_new[:3] - goal), P.speed_cap)
    assert (np.linalg.norm(x_new[3:]) > limit) == fast
    assert (P.eta * P.sigma * np.linalg.norm(x_new[:3] - goal) > P.speed_cap) == far
    np.testing.assert_allclose(float(s2.reward), ref, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(
        np.asarray(s2.obs), np.r_[(x_new[:3] - goal) / 1000, x_new[3:]], rtol=1e-5, atol=1e-6
    )


def test_termination_success(waypoint_env, env_fns):
    _, step = env_fns
    s = _state_at(waypoint_env, [10.5, 0, 0], [0, 0, 0], [-1.0, 0, 0])
    s2 = step(s, jnp.zeros(3, jnp.float32))
    assert float(s2.done) == 1 and float(s2.pipeline_state.success) == 1
    assert float(s2.info["time_limit"]) == 0 and float(s2.info["out_of_bounds"]) == 0
    # a near miss outside the sphere is not a success
    s = _state_at(waypoint_env, [12.0, 0, 0], [0, 0, 0], [0.0, 0, 0])
    assert float(step(s, jnp.zeros(3, jnp.float32)).done) == 0


def test_termination_out_of_bounds(waypoint_env, env_fns):
    _, step = env_fns
    s = _state_at(waypoint_env, [1499.0, 0, 0], [0, 0, 0], [5.0, 0, 0])
    s2 = step(s, jnp.zeros(3, jnp.float32))
    assert float(s2.done) == 1 and float(s2.info["out_of_bounds"]) == 1
    assert float(s2.pipeline_state.success) == 0 and float(s2.info["time_limit"]) == 0


def test_timeout_is_truncation_not_terminal():
    env = wrap_for_training(WaypointEnv(), episode_length=P.max_steps)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    s = jax.jit(env.reset)(keys)
    step = jax.jit(env.step)
    zero = jnp.zeros((2, 3), jnp.float32)
    for _ in range(P.max_steps - 1):
        s = step(s, zero)
        assert not np.any(np.asarray(s.done))  # hovering in place: neither success nor OOB
    s = step(s, zero)
    np.testing.assert_array_equal(np.asarray(s.done), 1)
    np.testing.assert_array_equal(np.asarray(s.info["truncation"]), 1)
    np.testing.assert_array_equal(np.asarray(s.info["time_limit"]), 1)


def test_reset_distribution_bounds_and_variance(waypoint_env):
    keys = jax.random.split(jax.random.PRNGKey(7), 10_000)
    start, goal = jax.jit(jax.vmap(waypoint_env.sample_task))(keys)
    scale = np.array(P.start_scale) * P.sample_half_width
    for x in (np.asarray(start), np.asarray(goal)):
        assert np.all(np.abs(x) <= scale + 1e-3)
        # U(-w, w) has variance w^2 / 3; 10,000 draws: relative SD of the estimate ~ 1.1%
        np.testing.assert_allclose(x.var(0), scale**2 / 3, rtol=0.05)
        assert np.all(np.abs(x.mean(0)) < 0.05 * scale)
    assert abs(np.corrcoef(np.asarray(start)[:, 0], np.asarray(goal)[:, 0])[0, 1]) < 0.05
    s = jax.vmap(waypoint_env.reset)(keys[:8])
    np.testing.assert_array_equal(np.asarray(s.pipeline_state.plant.rel[:, 0, 3:]), 0)


def test_auto_reset_draws_fresh_goals():
    """Few envs, many short episodes: each episode must get a new goal (brax replays the first)."""
    p = dataclasses.replace(P, max_time=20.0)
    env = wrap_for_training(WaypointEnv(p), episode_length=p.max_steps)
    s = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 4))

    def body(s, _):
        s = env.step(s, jnp.zeros((4, 3), jnp.float32))
        return s, s.pipeline_state.goal

    _, goals = jax.jit(lambda s: jax.lax.scan(body, s, None, length=200))(s)
    distinct = len(np.unique(np.asarray(goals).reshape(-1, 3).round(3), axis=0))
    assert distinct >= 4 * 10  # 4 envs x 10 episodes of 20 steps


def test_rollout_summaries_match_trajectory(waypoint_env):
    pol = lambda o: jnp.clip(-20.0 * o[:, :3] - 0.5 * o[:, 3:], -1, 1)
    keys = jax.random.split(jax.random.PRNGKey(5), 16)
    final, traj = rollout_episodes(waypoint_env, pol, keys, trajectory=True)
    summ = {k: np.asarray(v) for k, v in episode_summaries(final).items()}
    rel = np.asarray(traj["rel"], np.float64)
    alive = np.asarray(traj["alive"])
    start = np.asarray(jax.vmap(waypoint_env.reset)(keys).pipeline_state.plant.rel[:, 0, :3])
    pos = np.concatenate([start[None], rel[..., :3]], 0)
    dist = (np.linalg.norm(np.diff(pos, axis=0), axis=-1) * alive).sum(0)
    np.testing.assert_allclose(summ["distance_m"], dist, rtol=1e-4)
    np.testing.assert_allclose(summ["time_s"], alive.sum(0) * P.dt, rtol=1e-6)
    thrust = np.clip(np.asarray(traj["action"]), -1, 1) * P.f_c
    dv = (np.linalg.norm(thrust, axis=-1) / P.mass * P.dt * alive).sum(0)
    np.testing.assert_allclose(summ["delta_v"], dv, rtol=1e-4)
    assert np.all(summ["success"] == 1)


# ---- parameter validation: one test per field family --------------------------------------
@pytest.mark.parametrize(
    "field,value",
    [
        ("dt", 0.0),
        ("dt", -1.0),
        ("n", float("nan")),
        ("mass", 0.0),
        ("f_c", -1.0),
        ("max_time", float("inf")),
    ],
)
def test_invalid_physical_params(field, value):
    with pytest.raises(ValueError, match=field):
        WaypointParams(**{field: value})


@pytest.mark.parametrize("field", ["success_radius", "sample_half_width", "obs_position_scale"])
@pytest.mark.parametrize("value", [0.0, -5.0, float("nan")])
def test_invalid_radius_params(field, value):
    with pytest.raises(ValueError, match=field):
        WaypointParams(**{field: value})


@pytest.mark.parametrize(
    "field", ["alpha", "beta", "nu", "eta", "sigma", "success_bonus", "speed_cap"]
)
def test_invalid_reward_params(field):
    with pytest.raises(ValueError, match=field):
        WaypointParams(**{field: -1.0})
    with pytest.raises(ValueError, match=field):
        WaypointParams(**{field: float("nan")})


@pytest.mark.parametrize("value", [100.0, 600.0, -3.0])
def test_empty_or_inverted_bounds(value):
    with pytest.raises(ValueError, match="position_bound"):
        WaypointParams(position_bound=value)


@pytest.mark.parametrize(
    "value", [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0), (1.0, float("nan"), 1.0), (1.0, -2.5, 1.0), "abc"]
)
def test_invalid_shapes(value):
    with pytest.raises(ValueError, match="start_scale"):
        WaypointParams(start_scale=value)


def test_invalid_dtype_and_mismatched_plant():
    with pytest.raises(ValueError, match="dtype"):
        WaypointParams(dtype="float16")
    with pytest.raises(ValueError, match="dt"):
        WaypointEnv(WaypointParams(dt=1.0), plant=CWPlant(dt=0.5))
    with pytest.raises(ValueError, match="max_time"):
        WaypointParams(dt=10.0, max_time=5.0)


# ---- property test ---------------------------------------------------------------------------
_EPISODE = {}


def _episode_fn(p):
    """One jitted whole-episode function per params (cached: hypothesis reuses them)."""
    if p not in _EPISODE:
        env = WaypointEnv(p)

        def run(key, actions):
            s = env.reset(key)

            def body(s, a):
                s = env.step(s, a)
                return s, (s.obs, s.reward)

            return jax.lax.scan(body, s, actions)[1]

        _EPISODE[p] = jax.jit(run)
    return _EPISODE[p]


_PARAMS = [
    WaypointParams(max_time=60.0),
    WaypointParams(max_time=60.0, eta=0.0, success_bonus=0.0, f_c=50.0, mass=0.1),
    WaypointParams(max_time=60.0, dt=10.0, n=2e-3, sigma=5.0, success_radius=100.0),
]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.integers(0, len(_PARAMS) - 1),
    seed=st.integers(0, 2**31 - 1),
    scale=st.sampled_from([0.0, 1.0, 1e3, 1e30, 3e38]),
    sign=st.sampled_from([-1.0, 1.0]),
)
def test_finite_obs_and_rewards_for_any_finite_actions(which, seed, scale, sign):
    p = _PARAMS[which]
    rng = np.random.default_rng(seed)
    f32 = np.finfo(np.float32).max
    actions = np.clip(sign * scale * rng.standard_normal((p.max_steps, 3)), -f32, f32)
    actions = actions.astype(np.float32)  # finite, up to float32's largest
    obs, rew = _episode_fn(p)(jax.random.PRNGKey(seed), jnp.asarray(actions))
    assert np.all(np.isfinite(np.asarray(obs))) and np.all(np.isfinite(np.asarray(rew)))
