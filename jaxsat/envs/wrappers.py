"""Training wrappers: brax's Vmap/Episode wrappers with fresh resets and correct truncation.

brax's AutoResetWrapper replays each env's first start state forever; FreshAutoResetWrapper
draws a new start and goal for every episode from a per-env key carried in ``info``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

__all__ = ["FreshAutoResetWrapper", "TimeLimitEpisodeWrapper", "wrap_for_training"]


class TimeLimitEpisodeWrapper(EpisodeWrapper):
    """brax EpisodeWrapper that also honours the env's own time limit as a truncation.

    brax marks truncation only when its step counter hits episode_length and the env itself
    is not done; an env that ends an episode at its own time limit would then look terminal.
    """

    def step(self, state: State, action: jax.Array) -> State:
        state = super().step(state, action)
        own = state.info.get("time_limit")
        if own is not None:
            state.info["truncation"] = jnp.maximum(state.info["truncation"], own)
        return state


class FreshAutoResetWrapper(Wrapper):
    """Auto-reset to a freshly sampled episode (new start and goal) whenever one ends."""

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        state.info["reset_key"] = jax.vmap(lambda k: jax.random.fold_in(k, 0x5EED))(rng)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        if "steps" in state.info:
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state.info.update(steps=steps)
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])
        fresh = self.env.reset(keys[:, 1])
        done = state.done

        def where_done(x, y):
            d = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim))
            return jnp.where(d > 0, x, y)

        pipeline_state = jax.tree.map(where_done, fresh.pipeline_state, state.pipeline_state)
        obs = where_done(fresh.obs, state.obs)
        state.info["reset_key"] = keys[:, 0]
        return state.replace(pipeline_state=pipeline_state, obs=obs)


def wrap_for_training(
    env: Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
) -> Wrapper:
    """brax ``wrap_env_fn``: vmap, episode bookkeeping, fresh auto-reset."""
    if randomization_fn is not None:
        raise ValueError("wrap_for_training: randomization_fn is not supported by jaxsat envs")
    env = VmapWrapper(env)
    env = TimeLimitEpisodeWrapper(env, episode_length, action_repeat)
    return FreshAutoResetWrapper(env)
