"""Training wrappers: brax's Vmap/Episode wrappers with fresh resets and correct truncation.

brax's AutoResetWrapper replays each env's first start state forever; FreshAutoResetWrapper
draws a new start and goal for every episode from a per-env key carried in ``info``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from jaxsat.envs.sampling import hash_uniform

__all__ = ["FreshAutoResetWrapper", "TimeLimitEpisodeWrapper", "wrap_for_training"]


class TimeLimitEpisodeWrapper(EpisodeWrapper):
    """brax EpisodeWrapper that also honours the env's own time limit as a truncation.

    brax marks truncation only when its step counter hits episode_length and the env itself
    is not done; an env that ends an episode at its own time limit would then look terminal.
    """

    def reset(self, rng: jax.Array) -> State:
        # brax creates its counters with the default float dtype (float64 under x64); keep
        # them in the env's dtype so scan carries stay type-stable.
        state = super().reset(rng)
        dt = state.reward.dtype
        for k in ("steps", "truncation", "episode_done"):
            state.info[k] = state.info[k].astype(dt)
        state.info["episode_metrics"] = jax.tree.map(
            lambda x: x.astype(dt), state.info["episode_metrics"]
        )
        return state

    def step(self, state: State, action: jax.Array) -> State:
        state = super().step(state, action)
        own = state.info.get("time_limit")
        if own is not None:
            state.info["truncation"] = jnp.maximum(state.info["truncation"], own)
        return state


class FreshAutoResetWrapper(Wrapper):
    """Auto-reset to a freshly sampled episode (new start and goal) whenever one ends.

    Each env carries a uint32 seed and an episode counter; episode k comes from
    ``env.reset_from_uniform(hash_uniform(seed, k, env.uniforms_per_episode), key)`` (same
    distribution as ``reset``; the waypoint env: start and goal, the docking env: the
    deputy's start), its plant key from ``fold_in`` when the plant is stochastic or the env
    draws more at reset (``env.random_reset``: the safe env's obstacles).
    """

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        bits = jax.vmap(lambda k: jax.random.bits(jax.random.fold_in(k, 0x5EED), (), jnp.uint32))
        state.info["episode_seed"] = bits(rng)
        state.info["episode_count"] = jnp.zeros(rng.shape[:-1], jnp.uint32)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        if "steps" in state.info:
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state.info.update(steps=steps)
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        done = state.done
        count = state.info["episode_count"] + (done > 0).astype(jnp.uint32)
        seed = state.info["episode_seed"]
        fresh = jax.vmap(self._fresh_episode)(seed, count)

        def where_done(x, y):
            d = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim))
            return jnp.where(d > 0, x, y)

        pipeline_state = jax.tree.map(where_done, fresh.pipeline_state, state.pipeline_state)
        obs = where_done(fresh.obs, state.obs)
        state.info["episode_count"] = count
        return state.replace(pipeline_state=pipeline_state, obs=obs)

    def _fresh_episode(self, seed, count) -> State:
        base = self.env.unwrapped
        u = hash_uniform(seed, count, base.uniforms_per_episode)
        key = jax.random.PRNGKey(0)
        if base.plant.stochastic or getattr(base, "random_reset", False):
            key = jax.random.fold_in(jax.random.PRNGKey(seed), count)
        return base.reset_from_uniform(u, key)


def wrap_for_training(
    env: Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
) -> Wrapper:
    """brax ``wrap_env_fn``: vmap, episode bookkeeping, fresh auto-reset."""
    if randomization_fn is not None:
        raise ValueError("wrap_for_training: randomization_fn is not supported by jaxsat envs")
    env = VmapWrapper(env)
    env = TimeLimitEpisodeWrapper(env, episode_length, action_repeat)
    return FreshAutoResetWrapper(env)
