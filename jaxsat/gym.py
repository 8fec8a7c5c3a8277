"""Gymnasium adapters over the jitted envs, for RL libraries outside the JAX ecosystem.

    env = TaskGymEnv("docking", render_mode="rgb_array")    # any registered task with a gym id
    register_envs()                                          # gymnasium ids of the task registry
    env = gymnasium.make("jaxsat/Docking-v0")                # after register_envs()
    env = gymnasium.make("jaxsat.gym_ids:jaxsat/Docking-v0") # in a fresh process

``TaskGymEnv`` wraps a task of ``jaxsat.envs.make`` (its observation, action in [-1, 1], reward,
``terminated``/``truncated`` from ``info``, ``reset(options=...)`` through the task's
``start_from_options``, an ``rgb_array`` render: top (x-y) and side (x-z) views of the Hill
frame); keys come from the gymnasium seed, so a seeded reset is reproducible.

    env = WaypointGymEnv()                       # gymnasium.Env, one environment
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    venv = WaypointVectorEnv(num_envs=1024)      # gymnasium.vector.VectorEnv, one jitted batch
    obs, info = venv.reset(seed=0)               # obs (1024, 6) float32
    obs, rew, term, trunc, info = venv.step(actions)   # actions (1024, 3) in [-1, 1]

Observation (6,) float32 ((dr - dr_g)/1000, dv), action (3,) in [-1, 1] (thrust / f_c), reward
and termination of SPEC section 4 (``jaxsat.envs.WaypointEnv``): ``terminated`` on success or
out of bounds, ``truncated`` at the time limit. ``reset(options={"start": (3,), "goal": (3,)})``
starts a chosen episode (velocity 0). Keys come from the gymnasium seed (``np_random``), so a
seeded reset is reproducible. The vector env resets finished environments in the same step
(``AutoresetMode.SAME_STEP``): the returned observation is the new episode's first one and the
last observation of the finished episode is in ``info["final_obs"]`` (mask ``info["_final_obs"]``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from jaxsat.envs.registry import TASKS, make
from jaxsat.envs.waypoint import WaypointEnv, WaypointParams
from jaxsat.loop import tree_where

__all__ = [
    "TaskGymEnv",
    "WaypointGymEnv",
    "WaypointVectorEnv",
    "observation_space",
    "register_envs",
    "render_views",
]

_ACT_SPACE = spaces.Box(-1.0, 1.0, (3,), np.float32)


def observation_space(p: WaypointParams) -> spaces.Box:
    """The waypoint observation's Box (``WaypointEnv.observation_bounds``), float32."""
    low, high = WaypointEnv(p).observation_bounds()
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), (6,), np.float32)


def _episode_info(state) -> dict[str, np.ndarray]:
    es = state.pipeline_state
    return {
        "success": np.asarray(state.metrics["success"] > 0),
        "out_of_bounds": np.asarray(state.info["out_of_bounds"] > 0),
        "nonfinite_action": np.asarray(state.info["nonfinite_action"] > 0),
        "time_s": np.asarray(es.t, np.float64),
        "distance_m": np.asarray(es.distance, np.float64),
        "delta_v": np.asarray(es.delta_v, np.float64),
    }


def _check_action(action, shape) -> np.ndarray:
    a = np.asarray(action, np.float32)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    return a


def _task_options(options, params: WaypointParams, shape=(3,)):
    """reset(options={"start", "goal"}) -> (start, goal) arrays of the env's dtype, validated
    by ``WaypointParams.check_task`` (finite, inside the position bound), or None."""
    if not options:
        return None
    if not isinstance(options, dict) or set(options) != {"start", "goal"}:
        raise ValueError(
            f"reset options must be {{'start': {shape}, 'goal': {shape}}} in m, got "
            f"{sorted(options) if isinstance(options, dict) else options!r}"
        )
    start, goal = params.check_task(options["start"], options["goal"], shape, "reset option")
    return start.astype(params.dtype), goal.astype(params.dtype)


class WaypointGymEnv(gymnasium.Env):
    """One WaypointEnv (any single-agent plant) as a ``gymnasium.Env``; reset/step are jitted."""

    metadata = {"render_modes": []}

    def __init__(self, params: WaypointParams | None = None, plant=None):
        self.env = WaypointEnv(params, plant)
        self.observation_space = observation_space(self.env.params)
        self.action_space = _ACT_SPACE
        self._reset = jax.jit(self.env.reset)
        self._reset_to = jax.jit(self.env.reset_to)
        self._step = jax.jit(self.env.step)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        task = _task_options(options, self.env.params)
        self._state = self._reset(key) if task is None else self._reset_to(*task, key)
        info = {k: v.item() for k, v in _episode_info(self._state).items()}
        return np.asarray(self._state.obs, np.float32), info

    def step(self, action):
        if self._state is None:
            raise RuntimeError("WaypointGymEnv.step called before reset")
        s = self._state = self._step(self._state, jnp.asarray(_check_action(action, (3,))))
        truncated = bool(s.info["time_limit"] > 0)
        terminated = bool(s.done > 0) and not truncated
        info = {k: v.item() for k, v in _episode_info(s).items()}
        return np.asarray(s.obs, np.float32), float(s.reward), terminated, truncated, info


class WaypointVectorEnv(VectorEnv):
    """num_envs WaypointEnvs in one jitted, vmapped step, same-step auto-reset to fresh episodes."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, params: WaypointParams | None = None, plant=None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"WaypointVectorEnv.num_envs must be an int >= 1, got {num_envs!r}")
        self.env = env = WaypointEnv(params, plant)
        self.num_envs = num_envs
        self.single_observation_space = observation_space(env.params)
        self.single_action_space = _ACT_SPACE
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(_ACT_SPACE, num_envs)
        self.render_mode = None
        vreset = jax.vmap(env.reset)

        def reset(key):
            return vreset(jax.random.split(key, num_envs))

        def step(state, action, key):
            s = jax.vmap(env.step)(state, action)
            return s, tree_where(s.done > 0, reset(key), s)

        self._reset = jax.jit(reset)
        self._reset_to = jax.jit(jax.vmap(env.reset_to))
        self._step = jax.jit(step)
        self._state = None
        self._key = None

    def _next_key(self):
        self._key, k = jax.random.split(self._key)
        return k

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset every env; options {"start": (N,3), "goal": (N,3)} choose the episodes."""
        super().reset(seed=seed)
        self._key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        if options:
            start, goal = _task_options(options, self.env.params, (self.num_envs, 3))
            keys = jax.random.split(self._next_key(), self.num_envs)
            self._state = self._reset_to(start, goal, keys)
        else:
            self._state = self._reset(self._next_key())
        return np.asarray(self._state.obs, np.float32), _episode_info(self._state)

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("WaypointVectorEnv.step called before reset")
        a = jnp.asarray(_check_action(actions, (self.num_envs, 3)))
        s, self._state = self._step(self._state, a, self._next_key())
        done = np.asarray(s.done > 0)
        truncated = np.asarray(s.info["time_limit"] > 0)
        terminated = done & ~truncated
        info = _episode_info(s)
        info["final_obs"] = np.asarray(s.obs, np.float32)
        info["_final_obs"] = done
        obs = np.asarray(self._state.obs, np.float32)
        return obs, np.asarray(s.reward, np.float32), terminated, truncated, info


def register_envs() -> tuple[str, ...]:
    """Register every task of ``jaxsat.envs.registry.TASKS`` with a ``gym_id`` as a gymnasium
    id (``TaskGymEnv``; idempotent) -> the ids. gymnasium >= 1.0 loads no plugin entry points,
    so a process registers by calling this or by naming ``jaxsat.gym_ids`` in the id."""
    ids = []
    for name, task in TASKS.items():
        if task.gym_id is None:
            continue
        if task.gym_id not in gymnasium.registry:
            gymnasium.register(
                id=task.gym_id, entry_point="jaxsat.gym:TaskGymEnv", kwargs={"task": name}
            )
        ids.append(task.gym_id)
    return tuple(ids)


_VIEW = 160  # pixels per view


def render_views(pos: np.ndarray, half_width: float) -> np.ndarray:
    """RGB image (160, 320, 3) uint8: top (x-y) and side (x-z) views of the Hill frame, the
    chief (white) at the centre, the deputies pos (A, 3) m as red dots, +-half_width m shown
    (widened to keep every deputy in view)."""
    pos = np.asarray(pos, np.float64).reshape(-1, 3)
    w = max(half_width, 1.1 * float(np.abs(pos).max(initial=0.0)))
    img = np.full((_VIEW, 2 * _VIEW, 3), 16, np.uint8)
    img[_VIEW // 2, :] = img[:, _VIEW // 2] = img[:, _VIEW + _VIEW // 2] = 60  # axes
    img[:, _VIEW] = 120  # divider

    def pix(a, b, panel):
        col = int(np.clip((a / w + 1) * 0.5 * (_VIEW - 1), 0, _VIEW - 1)) + panel * _VIEW
        row = int(np.clip((1 - b / w) * 0.5 * (_VIEW - 1), 0, _VIEW - 1))
        return row, col

    for panel in (0, 1):
        r, c = pix(0.0, 0.0, panel)
        img[r - 2 : r + 3, c - 2 : c + 3] = 255
        for p in pos:
            r, c = pix(p[0], p[1 + panel], panel)
            img[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = (230, 40, 40)
    return img


class TaskGymEnv(gymnasium.Env):
    """One env of a registered task (``jaxsat.envs.make(task, **params)``) as a
    ``gymnasium.Env``; reset/step jitted. The task supplies the adapter hooks
    (``jaxsat.envs.registry``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str, render_mode: str | None = None, **params):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = env = make(task, **params)
        self.render_mode = render_mode
        low, high = env.observation_bounds()
        self.observation_space = spaces.Box(
            np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
        self._reset = jax.jit(env.reset)
        self._reset_to = jax.jit(env.reset_to)
        self._step = jax.jit(env.step)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        args = self.env.start_from_options(options) if options else None
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        self._state = self._reset(key) if args is None else self._reset_to(*args, key)
        host = jax.device_get(self._state)  # one transfer
        return np.asarray(host.obs, np.float32), self.env.episode_info(host)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("TaskGymEnv.step called before reset")
        a = _check_action(action, self.action_space.shape)
        self._state = self._step(self._state, a)
        s = jax.device_get(self._state)  # one transfer
        term, trunc = self.env.end_flags(s)
        obs = np.asarray(s.obs, np.float32)
        return obs, float(s.reward), term, trunc, self.env.episode_info(s)

    def render(self):
        if self.render_mode is None or self._state is None:
            return None
        return render_views(*self.env.render_positions(self._state))
