"""Weights as data: one program serves every policy of one network; the loop's policy field;
a robust filter fitted to the plant run; non-finite and misshapen actions in the env."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsat
from jaxsat import experiment
from jaxsat.experiment import run_scenario
from jaxsat.loop import ClosedLoop, FunctionPolicy, as_policy
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.registry import make_plant
from jaxsat.policy import LoadedPolicy
from jaxsat.rta.presets import plant_timing
from jaxsat.scenarios import experiment as paper_experiment


@pytest.fixture(scope="module")
def policies():
    return [jaxsat.load_policy(n) for n in ("ll_ppo", "ll_ppo_rta", "ll_ppo_robust")]


def test_loaded_policy_is_a_pytree_of_its_weights(policies):
    p = policies[0]
    leaves = jax.tree_util.tree_leaves(p)
    assert leaves and all(isinstance(a, jax.Array) and a.dtype == jnp.float32 for a in leaves)
    a, b = (jax.tree_util.tree_structure(q) for q in policies[:2])
    assert a == b  # one network: one structure, so one program
    q = jaxsat.load_policy("ll_ppo")  # the same policy loaded again: another object
    assert q.digest == p.digest and q != p and hash(q) != hash(p)  # identity, never by network
    assert len({q.digest for q in policies}) == 3 and all(len(q.digest) == 64 for q in policies)
    # a traced copy computes what the policy computes
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(5, 6)), jnp.float32)
    np.testing.assert_array_equal(jax.jit(lambda q, o: q(o))(p, obs), p(obs))


def test_one_program_for_every_policy(policies):
    sc = paper_experiment("exp1", "cw")
    before = experiment._run_batch._cache_size()
    res = [run_scenario(sc, p, runs=1)["time_s"] for p in policies]
    assert experiment._run_batch._cache_size() - before <= 1
    assert len({float(r[0]) for r in res}) == 3  # each policy's own weights were flown


def test_plain_functions_and_refusals():
    f = lambda obs: jnp.zeros(obs.shape[:-1] + (3,), jnp.float32)  # noqa: E731
    loop = ClosedLoop(CWPlant(), policy=f)
    assert isinstance(loop.policy, FunctionPolicy) and loop.policy.fn is f
    assert jax.tree_util.tree_leaves(loop.policy) == []
    assert as_policy(None) is None and as_policy(loop.policy) is loop.policy
    with pytest.raises(TypeError, match="callable"):
        ClosedLoop(CWPlant(), policy=3)
    lp = LoadedPolicy(f)
    assert lp.params is None and lp(jnp.ones((2, 6))).shape == (2, 3)


def test_robust_filter_fitted_to_the_plant_run(monkeypatch):
    """run_scenario's default filter is fitted to the plant passed in, not the scenario's."""
    sc = dataclasses.replace(paper_experiment("exp3", "cw"), rta_config=(("preset", "robust"),))
    sim = make_plant("sim")
    seen = {}

    def capture(loop, task, keys, **kw):
        seen["rta"] = loop.rta
        raise KeyboardInterrupt  # stop before compute

    monkeypatch.setattr(experiment, "_run_batch", capture)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(sc, lambda o: o[..., :3] * 0, plant=sim)
    period, latency, jitter = plant_timing(sim)
    p = seen["rta"].params
    assert (float(p.dt), float(p.latency), float(p.jitter)) == (period, latency, jitter)
    assert latency > 0 or jitter > 0  # the scenario's own (cw) plant has neither


def test_env_step_does_not_hide_a_nonfinite_action(waypoint_env, env_fns):
    reset, step = env_fns
    s = reset(jax.random.PRNGKey(0))
    bad = step(s, jnp.asarray([jnp.nan, 0.0, 0.0], jnp.float32))
    assert float(bad.done) == 1 and float(bad.info["nonfinite_action"]) == 1
    assert np.isnan(float(bad.reward))
    assert np.all(np.isfinite(np.asarray(bad.obs)))  # the plant stays finite (zero thrust)
    ok = step(s, jnp.zeros(3, jnp.float32))
    assert float(ok.info["nonfinite_action"]) == 0 and np.isfinite(float(ok.reward))


@pytest.mark.parametrize("shape", [(4,), (2, 3), ()])
def test_env_step_refuses_a_misshapen_action(waypoint_env, shape):
    s = waypoint_env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        waypoint_env.step(s, jnp.zeros(shape, jnp.float32))


def test_an_unpickled_policy_is_a_pytree_in_a_fresh_process(tmp_path, policies):
    """A policy sent to another process (a Ray worker) keeps its weights as data there: it is
    a pytree of its weights, not an opaque object whose weights a program would bake in."""
    import pickle
    import subprocess
    import sys

    f = tmp_path / "p.pkl"
    f.write_bytes(pickle.dumps(policies[0]))
    code = (
        "import pickle, sys, jax\n"
        f"p = pickle.loads(open({str(f)!r}, 'rb').read())\n"
        "print(len(jax.tree_util.tree_leaves(p)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.split()[-1]) == len(jax.tree_util.tree_leaves(policies[0])) > 0
