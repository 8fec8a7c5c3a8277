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

__all__ = [
    "FreshAutoResetWrapper",
    "TimeLimitEpisodeWrapper",
    "replace_done",
    "wrap_for_training",
]


def replace_done(done, fresh, current, budget: int | None = None):
    """``current`` (a pytree of (B, ...) rows) with each row where ``done`` (B,) is set replaced
    by ``fresh(rows)`` (rows: (M,) int indices -> the same pytree with M rows).

    budget None (or >= B): fresh(arange(B)) and a select, B new episodes per call. Else the
    done rows are gathered into ``budget`` slots, only those are made and scattered back, with
    all B made when more than ``budget`` are done (``lax.cond``; the same rows either way):
    for envs whose reset costs many steps (inspection's k-means). Call it outside any vmap
    over B (under a vmap the cond would run both branches)."""
    B = done.shape[0]
    hit = done > 0

    def everything(_):
        new = fresh(jnp.arange(B))

        def pick(x, y):
            d = jnp.reshape(hit, hit.shape + (1,) * (x.ndim - 1))
            return jnp.where(d, x, y).astype(jnp.result_type(y))  # the state's dtype

        return jax.tree.map(pick, new, current)

    if budget is None or budget >= B:
        return everything(None)

    def compact(_):
        rows = jnp.nonzero(hit, size=budget, fill_value=0)[0]
        to = jnp.where(jnp.arange(budget) < jnp.sum(hit), rows, B)  # B: out of range, dropped
        new = fresh(rows)
        return jax.tree.map(lambda c, x: jnp.asarray(c).at[to].set(x, mode="drop"), current, new)

    return jax.lax.cond(jnp.sum(hit) > budget, everything, compact, None)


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

        def fresh(rows):
            new = jax.vmap(self._fresh_episode)(seed[rows], count[rows])
            return new.pipeline_state, new.obs

        budget = self._reset_budget(done.shape[0])
        pipeline_state, obs = replace_done(done, fresh, (state.pipeline_state, state.obs), budget)
        state.info["episode_count"] = count
        return state.replace(pipeline_state=pipeline_state, obs=obs)

    def _reset_budget(self, n_envs: int) -> int | None:
        """Fresh episodes made per step: all n_envs, or for an env with a costly reset
        (``reset_budget_fraction``) that fraction of them (``replace_done``)."""
        frac = getattr(self.env.unwrapped, "reset_budget_fraction", None)
        return None if frac is None else max(1, int(n_envs * frac))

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
