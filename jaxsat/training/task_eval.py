"""A policy on fresh episodes of a registered task: success rate and per-term step counts.

``evaluate_task(policy, env, episodes, seed)`` runs ``episodes`` episodes of a brax task env
(``jaxsat.envs.make``) side by side from ``env.reset`` on keys split from ``seed``, the
policy deterministic (obs -> action), until every episode has ended or the env's longest
episode (``env.params.max_steps``) has passed. Per episode it keeps the sum of each of the
env's ``metric_names`` (0/1 per step: the episode's end) and the number of steps at which
each of its ``reward_terms`` is nonzero (docking: ``velocity_constraint`` < 0 is a step above
the speed limit), counted up to and including the step that ends the episode.

Returned (plain floats and ints): ``episodes``, ``success_rate`` (the recipe's success
metric), ``<metric>_rate`` for every metric, ``steps`` (steps taken, all episodes),
``episode_length_mean``, ``<term>_steps`` and ``<term>_episodes`` (episodes with at least one
such step) for every reward term.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.loop import as_policy

__all__ = ["evaluate_task", "episode_stats"]


def episode_stats(policy, env, keys: jax.Array) -> dict:
    """Per-episode arrays (E,) for the episodes started from ``env.reset(keys[i])`` under
    ``policy`` (a LoadedPolicy or a plain obs -> action function):
    ``length`` steps, each metric's sum and each reward term's nonzero-step count."""
    metrics, terms = tuple(env.metric_names), tuple(env.reward_terms)
    max_steps = int(env.params.max_steps)
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)

    @jax.jit
    def run(pol, keys):
        def body(carry):
            t, state, alive, length, msum, tsum = carry
            new = step(state, pol(state.obs))
            a = alive.astype(jnp.int32)
            length = length + a
            msum = {k: msum[k] + a * (new.metrics[k] > 0) for k in metrics}
            tsum = {k: tsum[k] + a * (new.info[k] != 0) for k in terms}
            return t + 1, new, alive & (new.done <= 0), length, msum, tsum

        def cond(carry):
            return (carry[0] < max_steps) & jnp.any(carry[2])

        e = keys.shape[0]
        zeros = jnp.zeros((e,), jnp.int32)
        carry = (
            jnp.int32(0),
            reset(keys),
            jnp.ones((e,), bool),
            zeros,
            {k: zeros for k in metrics},
            {k: zeros for k in terms},
        )
        _, _, _, length, msum, tsum = jax.lax.while_loop(cond, body, carry)
        return length, msum, tsum

    length, msum, tsum = run(as_policy(policy), keys)
    return {
        "length": np.asarray(length),
        **{f"metric/{k}": np.asarray(v) for k, v in msum.items()},
        **{f"term/{k}": np.asarray(v) for k, v in tsum.items()},
    }


def evaluate_task(policy, env, episodes: int, seed: int, success: str = "success") -> dict:
    """Summary of ``episode_stats`` over ``episodes`` fresh episodes from ``seed`` (module
    docstring); success: the metric that is the task's success."""
    if not (isinstance(episodes, int) and not isinstance(episodes, bool) and episodes >= 1):
        raise ValueError(f"evaluate_task: episodes must be an integer >= 1, got {episodes!r}")
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    st = episode_stats(policy, env, keys)
    out = {
        "episodes": episodes,
        "success_rate": float(np.mean(st[f"metric/{success}"] > 0)),
        "steps": int(st["length"].sum()),
        "episode_length_mean": float(st["length"].mean()),
    }
    for k in env.metric_names:
        out[f"{k}_rate"] = float(np.mean(st[f"metric/{k}"] > 0))
    for k in env.reward_terms:
        out[f"{k}_steps"] = int(st[f"term/{k}"].sum())
        out[f"{k}_episodes"] = int(np.sum(st[f"term/{k}"] > 0))
    return out
