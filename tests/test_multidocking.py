"""Multi-deputy docking: the peer's MultiDocking-v0 rules (shared violation sum, first end
ends all, its status chain) and the default's (collisions, docked deputies leave, all must
dock) on constructed states, against the single-deputy formulas in numpy; the PettingZoo API."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_docking import _peer_step

from jaxsat.envs import make
from jaxsat.envs.docking import STATUS_NAMES


@pytest.fixture(scope="module")
def envs():
    out = {}
    for mode in ("peer", "fixed"):
        env = make("multi-docking", peer_compatible=mode == "peer", dtype="float64")
        out[mode] = (env, jax.jit(env.reset_to), jax.jit(env.step))
    return out


def _run(envs, mode, starts, steps=1, action=None):
    env, reset_to, step = envs[mode]
    s = reset_to(jnp.asarray(starts, jnp.float64), jax.random.PRNGKey(0))
    a = jnp.zeros((2, 3)) if action is None else jnp.asarray(action)
    for _ in range(steps):
        s = step(s, a)
    return s


def _status(s):
    return [STATUS_NAMES[int(c)] for c in s.info["status"]]


DOCK = [0.3, 0.0, 0.0, -0.15, 0.0, 0.0]  # docks in one step
FAR = [0.0, 120.0, 0.0, 0.0, -0.05, 0.0]


@pytest.mark.parametrize("mode", ["peer", "fixed"])
def test_rewards_per_deputy_match_the_single_formulas(envs, mode):
    starts = np.array([[80.0, -60.0, 45.0, 0.05, -0.1, 0.02], FAR])
    u = np.array([[0.3, -0.7, 0.1], [-1.0, 0.2, 0.5]])
    s = _run(envs, mode, starts, action=u)
    for i in range(2):
        x, r, terms, _, _ = _peer_step(starts[i], u[i], 1.0, 0.0, peer=mode == "peer")
        np.testing.assert_allclose(s.obs[i, :6], x, rtol=1e-12, atol=1e-12)
        assert float(s.reward[i]) == pytest.approx(r, abs=1e-12)
    assert float(s.done) == 0.0 and _status(s) == ["Running", "Running"]


def test_peer_first_end_ends_all(envs):
    s = _run(envs, "peer", [DOCK, FAR])
    assert float(s.done) == 1.0 and _status(s) == ["Success", "Running"]
    assert s.info["terminated"].tolist() == [1.0, 1.0] == s.info["truncated"].tolist()


def test_peer_shared_violation_sum_in_deputy_order(envs):
    # each deputy 3.x m/s over its limit: deputy 0 sees ~3.3 (< 5), deputy 1 the sum (> 5)
    fast = [[100.0, 0.0, 0.0, 0.0, 3.7, 0.0], [0.0, 100.0, 0.0, 3.7, 0.0, 0.0]]
    s = _run(envs, "peer", fast)
    assert _status(s) == ["Running", "Max Velocity Violation"] and float(s.done) == 1.0
    s = _run(envs, "fixed", fast)  # the default sums per deputy
    assert _status(s) == ["Running", "Running"] and float(s.done) == 0.0


def test_collision_ends_the_episode(envs):
    pair = [[100.0, 0.0, 0.0, 0.0, 0.0, 0.0], [100.3, 0.0, 0.0, 0.0, 0.0, 0.0]]
    s = _run(envs, "fixed", pair)
    assert _status(s) == ["Collision", "Collision"] and float(s.done) == 1.0
    assert s.info["collision"].tolist() == [-1.0, -1.0]
    assert s.info["terminated"].tolist() == [1.0, 1.0]
    assert float(s.metrics["collision"]) == 1.0
    s = _run(envs, "peer", pair)  # the peer's env has no collision check
    assert float(s.done) == 0.0 and s.info["collision"].tolist() == [0.0, 0.0]


def test_docked_deputy_leaves_and_all_must_dock(envs):
    env, reset_to, step = envs["fixed"]
    late = [1.0, 0.0, 0.0, -0.1, 0.0, 0.0]  # docks after ~9 s
    s = reset_to(jnp.asarray([DOCK, late]), jax.random.PRNGKey(0))
    s = step(s, jnp.zeros((2, 3)))
    assert _status(s) == ["Success", "Running"] and float(s.done) == 0.0
    assert s.info["terminated"].tolist() == [1.0, 0.0]
    steps = 1
    while not float(s.done) and steps < 30:
        steps += 1
        s1 = step(s, jnp.ones((2, 3)) * jnp.array([[1.0], [0.0]]))  # deputy 0's thrust: ignored
        assert float(s1.reward[0]) == 0.0
        np.testing.assert_allclose(
            s1.pipeline_state.delta_v[0], s.pipeline_state.delta_v[0], atol=0
        )
        s = s1
    assert _status(s) == ["Success", "Success"] and float(s.metrics["success"]) == 1.0
    assert s.info["terminated"].tolist() == [0.0, 1.0] and steps < 20


def test_pettingzoo_parallel_api():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from jaxsat.pettingzoo import parallel_env

    for peer in (False, True):
        parallel_api_test(parallel_env("multi-docking", peer_compatible=peer), num_cycles=100)
    env = parallel_env("multi-docking", num_deputies=3, render_mode="rgb_array")
    a, _ = env.reset(seed=4)
    b, _ = env.reset(seed=4)
    assert all(np.array_equal(a[k], b[k]) for k in a) and len(a) == 3
    starts = np.array([DOCK, FAR, [0.0, 0.0, 130.0, 0.0, 0.0, 0.0]])
    obs, _ = env.reset(options={"deputies": starts})
    np.testing.assert_allclose(obs["deputy_0"][:6], DOCK, rtol=1e-6)
    _, rew, term, trunc, infos = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert term == {"deputy_0": True, "deputy_1": False, "deputy_2": False}
    assert env.agents == ["deputy_1", "deputy_2"] and infos["deputy_0"]["status"] == "Success"
    assert env.render().shape == (160, 320, 3)
    with pytest.raises(ValueError, match="not a live agent"):
        env.step({"deputy_0": np.zeros(3, np.float32)})
    with pytest.raises(ValueError, match="deputies"):
        env.reset(options={"deputies": np.zeros((2, 6))})
