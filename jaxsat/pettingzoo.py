"""PettingZoo parallel API over the multi-agent tasks (``pettingzoo`` is an optional dependency).

    env = parallel_env("multi-docking", num_deputies=3, render_mode="rgb_array")
    env = parallel_env("multi-inspection", num_deputies=2)   # shared point pool
    obs, infos = env.reset(seed=0)                # {"deputy_0": (8,) float32, ...}
    actions = {a: env.action_space(a).sample() for a in env.agents}
    obs, rewards, terms, truncs, infos = env.step(actions)

Agents are ``deputy_0`` .. ``deputy_{N-1}``; each observes and acts as in the single-deputy task.
An agent leaves ``agents`` when it terminates or truncates (a docked deputy, by default, while
the others go on; every agent when the episode ends). ``reset(seed=s)`` is reproducible;
``reset(options={"deputies": (N, 6)})`` starts from given states (m, m/s, validated;
multi-inspection: plus ``"sun_angle"``, rad; the task's ``start_from_options``); other
option keys are ignored, as the PettingZoo API test requires (``pettingzoo.test.parallel_api_test``
resets with ``options={"options": 1}``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jaxsat.envs.docking import STATUS_NAMES
from jaxsat.envs.registry import make
from jaxsat.gym import render_views

__all__ = ["parallel_env", "JaxsatParallelEnv"]


class JaxsatParallelEnv(ParallelEnv):
    """A multi-agent task of ``jaxsat.envs.make`` as a PettingZoo ``ParallelEnv``."""

    metadata = {"name": "jaxsat_multi_docking_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, name: str = "multi-docking", render_mode: str | None = None, **params):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = env = make(name, **params)
        if not hasattr(env, "num_deputies"):
            raise ValueError(f"task {name!r} is single-agent: use jaxsat.gym.TaskGymEnv")
        self.render_mode = render_mode
        self.possible_agents = [f"deputy_{i}" for i in range(env.num_deputies)]
        self.agents: list[str] = []
        low, high = env.single.observation_bounds()
        self._obs_space = spaces.Box(
            np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32
        )
        self._act_space = spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
        self._reset = jax.jit(env.reset)
        self._reset_to = jax.jit(env.reset_to)
        self._step = jax.jit(env.step)
        self._state = None
        self._rng = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        args = None
        if options and "deputies" in options:  # other keys are ignored (module docstring)
            args = self.env.start_from_options(options)
        key = jax.random.PRNGKey(int(self._rng.integers(0, 2**31 - 1)))
        self._state = self._reset(key) if args is None else self._reset_to(*args, key)
        self.agents = list(self.possible_agents)
        host = jax.device_get(self._state)
        obs = {a: np.asarray(host.obs[i], np.float32) for i, a in enumerate(self.agents)}
        return obs, {a: self._info(host, i) for i, a in enumerate(self.possible_agents)}

    def step(self, actions: dict[str, Any]):
        if self._state is None or not self.agents:
            raise RuntimeError("JaxsatParallelEnv.step called before reset or after the end")
        u = np.zeros((len(self.possible_agents), 3), np.float32)
        for a, act in actions.items():
            if a not in self.agents:
                raise ValueError(f"action for {a!r}, which is not a live agent: {self.agents}")
            act = np.asarray(act, np.float32)
            if act.shape != (3,):
                raise ValueError(f"action of {a!r} must have shape (3,), got {act.shape}")
            u[self.possible_agents.index(a)] = act
        self._state = self._step(self._state, jnp.asarray(u))
        s = jax.device_get(self._state)
        idx = {a: self.possible_agents.index(a) for a in self.agents}
        obs = {a: np.asarray(s.obs[i], np.float32) for a, i in idx.items()}
        rew = {a: float(s.reward[i]) for a, i in idx.items()}
        done = bool(s.done > 0)
        term = {a: bool(s.info["terminated"][i] > 0) for a, i in idx.items()}
        trunc = {a: bool(s.info["truncated"][i] > 0) for a, i in idx.items()}
        if done:  # the episode is over for every agent
            term = {a: term[a] or not trunc[a] for a in idx}
        infos = {a: self._info(s, i) for a, i in idx.items()}
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return obs, rew, term, trunc, infos

    def render(self):
        if self.render_mode is None or self._state is None:
            return None
        rel = np.asarray(self.env.plant.true_state(self._state.pipeline_state.plant))
        return render_views(rel[:, :3], 1.2 * self.env.params.start_radius[1])

    def close(self):
        self._state = None

    def _info(self, host, i: int) -> dict[str, Any]:
        return {
            "reward_components": {k: float(host.info[k][i]) for k in self.env.reward_terms},
            "status": STATUS_NAMES[int(host.info["status"][i])],
        }


def parallel_env(name: str = "multi-docking", **kwargs) -> JaxsatParallelEnv:
    """The PettingZoo parallel env of the multi-agent task `name` (``jaxsat.envs.make``)."""
    return JaxsatParallelEnv(name, **kwargs)
