"""Batched rollouts: jit(scan(vmap(step))) over a batch of episodes.

``rollout_episodes`` runs one episode per key of a single-agent brax-style env (e.g.
``WaypointEnv``) under a policy ``obs (B, 6) -> action (B, 3)``; finished episodes are
frozen (no auto-reset), so the final env states hold each episode's summary.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxsat.loop import as_policy, tree_where

__all__ = ["rollout_episodes", "episode_summaries"]


def rollout_episodes(
    env,
    policy: Callable[[jax.Array], jax.Array],
    keys: jax.Array,
    num_steps: int | None = None,
    trajectory: bool = False,
):
    """Roll out len(keys) episodes for num_steps (default: the env's max_steps).

    Returns (final brax State batched (B, ...), traj) where traj is None or, with
    trajectory=True, a dict of time-major arrays: 'rel' (T, B, 6) true Hill state after each
    step, 'action' (T, B, 3), 'reward' (T, B), 'alive' (T, B) (1 while the episode runs).
    The policy is data (a ``LoadedPolicy``'s weights are arguments of the program).
    """
    return _rollout(env, as_policy(policy), keys, num_steps, trajectory)


@functools.partial(jax.jit, static_argnames=("env", "num_steps", "trajectory"))
def _rollout(
    env,
    policy: Callable[[jax.Array], jax.Array],
    keys: jax.Array,
    num_steps: int | None = None,
    trajectory: bool = False,
):
    num_steps = env.params.max_steps if num_steps is None else num_steps
    state0 = jax.vmap(env.reset)(keys)
    step = jax.vmap(env.step)

    def body(state, _):
        ended = state.done > 0
        action = policy(state.obs)
        nxt = step(state, action)
        nxt = tree_where(ended, state, nxt)  # finished episodes stay frozen
        out = None
        if trajectory:
            rel = jax.vmap(env.plant.true_state)(nxt.pipeline_state.plant)[:, 0]
            out = {
                "rel": rel,
                "action": action,
                "reward": jnp.where(ended, 0.0, nxt.reward),
                "alive": (~ended).astype(nxt.reward.dtype),
            }
        return nxt, out

    final, traj = jax.lax.scan(body, state0, None, length=num_steps)
    return final, traj


def episode_summaries(final_state) -> dict[str, jax.Array]:
    """Per-episode metrics (B,) from a final batched State of ``rollout_episodes``."""
    es = final_state.pipeline_state
    return {
        "success": es.success,
        "time_s": es.t,
        "distance_m": es.distance,
        "delta_v": es.delta_v,
        "straight_m": es.straight,
        "peak_speed": es.peak_speed,
    }
