"""Episodes of a registered task (``jaxsat.envs.make``) under a policy and an RTA zoo filter,
batched over episodes in one jitted program.

    res = run_episodes("docking", policy, episodes=64, rta="docking3d-explicit-optimization")
    res["success"]  # (64,) 0/1; summarize_episodes(res) -> {"success_rate": ..., ...}

The filter sits between the policy and the env: the policy's action a (A, 3) in [-1, 1] is the
desired thrust u_des = clip(a) f_c (N); the filter (``jaxsat.rta.zoo``, built on the task's own
mass and mean motion) filters each deputy's Hill state (the plant's measurement) and the env
steps on u / f_c, exactly as a filter inside the env's closed loop (the env clips to [-1, 1]
and applies thrust = f_c action). Stateless zoo filters go through ``ZooRTA`` (a non-finite
state or action gives zero thrust); stateful ones (latched Simplex, delta-v budget) keep
their state over the episode (``init`` at the reset). The paper's presets (pure, default,
robust) are the zoo's "lincs" filter with that preset, on the waypoint task only.

Per-episode metrics (numpy (E,)): ``success`` (the env's per-step success metric reached
before the end), ``return`` (summed reward, summed over agents), ``steps``, ``time_s``, each of
the env's per-step 0/1 ``metric_names`` reached (docking: crash, out_of_bounds, timeout,
velocity_violation), ``delta_v`` (thrusters' sum |F_i| dt / m, mean over agents, m/s),
``min_distance_m`` and ``final_distance_m`` (to the chief, the closest agent), ``max_speed``
(m/s) and, with a filter, ``rta_active_fraction``, ``mean_intervention`` (N) and
``rta_binding_<name>`` (the fraction of the episode's agent-steps in which each of the
filter's names bound, ``jaxsat.rta.zoo.binding_fractions``).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.envs.docking import _isotropic
from jaxsat.envs.registry import TASK_NAMES, TASKS, task_params
from jaxsat.rta import zoo
from jaxsat.rta.zoo.registry import RTA_PRESET_NAMES, is_zoo_filter

__all__ = [
    "DEFAULT_POLICIES",
    "EPISODE_TASKS",
    "START_FACTORS",
    "check_policy_task",
    "docking_starts",
    "episode_filter",
    "episode_keys",
    "episode_keys_of",
    "episode_metric_names",
    "run_episodes",
    "summarize_episodes",
]

#: Tasks whose episodes this module runs (single-deputy and multi-deputy docking, waypoints).
EPISODE_TASKS = tuple(t for t in ("waypoint", "docking", "multi-docking") if t in TASKS)


#: The shipped policy a task runs when none is given (None: --policy is required).
DEFAULT_POLICIES: dict[str, str | None] = {
    "waypoint": "ll_ppo",
    "docking": "docking_ppo",
    "multi-docking": None,
}


def _check_task(task: str) -> None:
    if task not in EPISODE_TASKS:
        raise ValueError(
            f"task must be one of {', '.join(EPISODE_TASKS)} (episodes of the task registry; "
            f"registered: {', '.join(TASK_NAMES)}), got {task!r}"
        )


@functools.lru_cache(maxsize=32)
def _env(task: str, params: tuple):
    return TASKS[task].factory(task_params(task, **dict(params)))


def _agents(env) -> int:
    return int(getattr(env, "num_deputies", 1))


def check_policy_task(policy, task: str, env=None, name: str | None = None) -> None:
    """Refuse (one-line ValueError) a policy trained on another task or for another
    observation size: policy.json's ``task`` (absent: "waypoint") and its network's
    observation size against the task's. A plain callable carries neither and passes."""
    env = _env(task, ()) if env is None else env
    meta = getattr(policy, "meta", None) or {}
    net = getattr(policy, "network_config", None) or {}
    shown = f"--policy {name}" if name else "the policy"
    trained = meta.get("task", "waypoint") if (meta or net) else None
    if trained is not None and trained != task:
        raise ValueError(
            f"{shown} was trained on task {trained!r}, not {task!r}: give a policy of task "
            f"{task!r} (observation size {env.observation_size})"
        )
    obs = net.get("observation_size")
    if obs is not None and obs != env.observation_size:
        raise ValueError(
            f"{shown} takes {obs} observations and task {task!r} gives "
            f"{env.observation_size}: give a policy of task {task!r}"
        )


def episode_filter(rta: str | None, task: str, params: tuple = ()):
    """The zoo filter of a command's --rta value for a task (None for None / "off"): a zoo
    name built on the task's mass and mean motion (where the filter takes them; multi-deputy
    filters with the task's deputy count), a preset (pure, default, robust) as "lincs" on the
    waypoint task (refused on the others: the paper's filter keeps 50 m off the chief)."""
    if rta in (None, "off"):
        return None
    env = _env(task, params)
    p = env.params
    if rta in RTA_PRESET_NAMES:
        if task != "waypoint":
            raise ValueError(
                f"--rta {rta}: the paper's filter keeps its r_c (50 m) off the chief, the "
                f"waypoint task's geometry; task {task!r} takes an RTA zoo filter"
            )
        return zoo.make("lincs", preset=rta, n=float(p.n))
    if not is_zoo_filter(rta):
        raise ValueError(f"unknown RTA filter {rta!r}")
    allowed = zoo.parameters(rta)
    kw = {"m": float(p.mass), "n": float(p.n), "u_max": float(p.f_c)}
    if "num_deputies" in allowed:
        kw["num_deputies"] = _agents(env)
        if kw["num_deputies"] < 2:
            raise ValueError(f"--rta {rta}: a multi-deputy filter needs a multi-deputy task")
    filt = zoo.make(rta, **{k: v for k, v in kw.items() if k in allowed})
    sys_ = filt.system
    if sys_.dim != 3 or getattr(sys_, "state_dim", 6) != 6:
        raise ValueError(
            f"--rta {rta}: filters 3D Hill states of size {sys_.state_dim}, task {task!r} "
            "gives (A, 6) deputy states; choose a 3D docking filter"
        )
    return filt


def episode_metric_names(task: str, filt=None, params: tuple = ()) -> tuple[str, ...]:
    """The per-episode metrics ``run_episodes`` returns for this task and filter, in order."""
    env = _env(task, params)
    names = ["success", "return", "steps", "time_s", *env.metric_names]
    names = [n for i, n in enumerate(names) if n not in names[:i]]
    names += ["delta_v", "min_distance_m", "final_distance_m", "max_speed"]
    if filt is not None:
        names += ["rta_active_fraction", "mean_intervention"]
        names += [f"rta_binding_{k}" for k in filt.names]
    return tuple(names)


def _filter_step(filt, fs, meas, u_des, dt):
    """(u (A, 3), active (A,), intervention (A,), binding (A, C), next filter state)."""
    ok = jnp.all(jnp.isfinite(meas), -1) & jnp.all(jnp.isfinite(u_des), -1)
    if hasattr(filt, "init"):
        m = jnp.where(ok[:, None], meas, 0.0)
        u, info, fs = filt.step(fs, m, jnp.where(ok[:, None], u_des, 0.0), dt)
        u = jnp.where(ok[:, None], u, 0.0)
        return u, info.active | ~ok, jnp.linalg.norm(u - u_des, axis=-1), info.binding, fs
    u, info = zoo.ZooRTA(filt, step_size=dt)(meas, None, u_des, None)
    return u, info.active, info.intervention, info.binding, fs


def _episode(env, filt, steps, policy, key, start):
    p = env.params
    A = _agents(env)
    dt, f_c, mass = float(p.dt), float(p.f_c), float(p.mass)
    state = env.reset(key) if start is None else env.reset_to(start, key)
    fs = filt.init((A,)) if filt is not None and hasattr(filt, "init") else None
    C = 0 if filt is None else len(filt.names)
    extra = tuple(k for k in env.metric_names if k != "success")

    def meas_of(st):
        return jnp.asarray(env.plant.observe(st.pipeline_state.plant), jnp.float64)[:A]

    d0 = jnp.min(jnp.linalg.norm(meas_of(state)[:, :3], axis=-1))
    acc0 = {
        "alive": jnp.ones((), bool),
        "success": jnp.zeros((), bool),
        "return": jnp.zeros((), jnp.float64),
        "steps": jnp.zeros((), jnp.int32),
        "ended": {k: jnp.zeros((), bool) for k in extra},
        "delta_v": jnp.zeros((), jnp.float64),
        "min_d": d0,
        "final_d": d0,
        "max_v": jnp.max(jnp.linalg.norm(meas_of(state)[:, 3:], axis=-1)),
        "active": jnp.zeros((), jnp.float64),
        "interv": jnp.zeros((), jnp.float64),
        "binding": jnp.zeros((C,), jnp.float64),
    }

    def body(carry, _):
        st, fs, acc = carry
        action = jnp.asarray(policy(st.obs), jnp.float64).reshape(A, 3)
        u_des = jnp.clip(action, -1.0, 1.0) * f_c
        if filt is None:
            u = u_des
            act = interv = jnp.zeros((A,))
            bind = jnp.zeros((A, C))
        else:
            u, act, interv, bind, fs = _filter_step(filt, fs, meas_of(st), u_des, dt)
        out = (u / f_c).astype(st.obs.dtype)
        nxt = env.step(st, out[0] if A == 1 else out)
        live = acc["alive"]
        w = live.astype(jnp.float64)
        meas = meas_of(nxt)
        d = jnp.min(jnp.linalg.norm(meas[:, :3], axis=-1))
        applied = jnp.clip(u, -f_c, f_c)
        acc = {
            "alive": live & ~(nxt.done > 0),
            "success": acc["success"] | (live & (nxt.metrics["success"] > 0)),
            "return": acc["return"] + w * jnp.sum(jnp.asarray(nxt.reward, jnp.float64)),
            "steps": acc["steps"] + live.astype(jnp.int32),
            "ended": {k: acc["ended"][k] | (live & (nxt.metrics[k] > 0)) for k in extra},
            "delta_v": acc["delta_v"] + w * jnp.sum(jnp.abs(applied)) * dt / mass / A,
            "min_d": jnp.where(live, jnp.minimum(acc["min_d"], d), acc["min_d"]),
            "final_d": jnp.where(live, d, acc["final_d"]),
            "max_v": jnp.where(
                live,
                jnp.maximum(acc["max_v"], jnp.max(jnp.linalg.norm(meas[:, 3:], axis=-1))),
                acc["max_v"],
            ),
            "active": acc["active"] + w * jnp.mean(act.astype(jnp.float64)),
            "interv": acc["interv"] + w * jnp.mean(interv),
            "binding": acc["binding"] + w * jnp.mean(bind.astype(jnp.float64), axis=0),
        }
        return (nxt, fs, acc), None

    (_, _, acc), _ = jax.lax.scan(body, (state, fs, acc0), None, length=steps)
    n = jnp.maximum(acc["steps"], 1).astype(jnp.float64)
    out = {
        "success": acc["success"].astype(jnp.float64),
        "return": acc["return"],
        "steps": acc["steps"].astype(jnp.float64),
        "time_s": acc["steps"] * dt,
        **{k: v.astype(jnp.float64) for k, v in acc["ended"].items()},
        "delta_v": acc["delta_v"],
        "min_distance_m": acc["min_d"],
        "final_distance_m": acc["final_d"],
        "max_speed": acc["max_v"],
    }
    if filt is not None:
        out["rta_active_fraction"] = acc["active"] / n
        out["mean_intervention"] = acc["interv"] / n
        for i, k in enumerate(filt.names):
            out[f"rta_binding_{k}"] = acc["binding"][i] / n
    return out


@functools.partial(jax.jit, static_argnames=("env", "filt", "steps"))
def _episodes(env, filt, steps, policy, keys, starts):
    if starts is None:
        return jax.vmap(lambda k: _episode(env, filt, steps, policy, k, None))(keys)
    return jax.vmap(lambda k, s: _episode(env, filt, steps, policy, k, s))(keys, starts)


def episode_keys_of(seed: int, ids) -> jax.Array:
    """Episode keys fold_in(PRNGKey(seed), id) of the episode ids (E,) -> (E, 2)."""
    base = jax.random.PRNGKey(seed)
    ids = jnp.asarray(np.asarray(ids, np.uint32))
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(ids)


def episode_keys(seed: int, episodes: int) -> jax.Array:
    """Episode i's key for i < episodes: ``episode_keys_of(seed, range(episodes))``."""
    return episode_keys_of(seed, np.arange(episodes))


#: Per-episode start factors of the docking task (rare events perturb them; m, m/s).
START_FACTORS = ("start_distance", "start_speed")


def docking_starts(task: str, keys, distance, speed, params: dict | None = None) -> np.ndarray:
    """Docking starts (E, 6) at the given distances (E,) m and speeds (E,) m/s, clipped to
    the task's range (docking_radius..max_distance, speed >= 0), directions uniform on the
    sphere from each episode's key (fold_in(key, 1)) -> numpy float64."""
    if task != "docking":
        raise ValueError(f"start factors {START_FACTORS} are docking's, not task {task!r}'s")
    p = task_params(task, **(params or {}))
    d = np.clip(np.asarray(distance, np.float64), p.docking_radius * 1.0001, p.max_distance)
    v = np.clip(np.asarray(speed, np.float64), 0.0, None)

    def one(key, r, s):
        u = jax.random.uniform(jax.random.fold_in(key, 1), (4,), jnp.float64)
        return jnp.concatenate(
            [_isotropic(r, u[0], 2 * jnp.pi * u[1]), _isotropic(s, u[2], 2 * jnp.pi * u[3])]
        )

    return np.asarray(jax.vmap(one)(jnp.asarray(keys), jnp.asarray(d), jnp.asarray(v)))


def run_episodes(
    task: str,
    policy,
    *,
    episodes: int | None = None,
    seed: int = 0,
    rta=None,
    params: dict | None = None,
    keys=None,
    starts=None,
) -> dict[str, np.ndarray]:
    """``episodes`` episodes of ``task`` (or one per row of ``keys`` (E, 2)) -> per-episode
    metrics (``episode_metric_names``), numpy (E,). rta: None / "off", a preset or a zoo name
    (``episode_filter``), or a zoo filter object; params: the task's parameters; starts:
    (E, ...) given starts (``reset_to``'s first argument: docking (E, 6), multi-docking
    (E, N, 6)) instead of the task's random ones."""
    _check_task(task)
    items = tuple(sorted((params or {}).items()))
    env = _env(task, items)
    filt = episode_filter(rta, task, items) if (rta is None or isinstance(rta, str)) else rta
    check_policy_task(policy, task, env)
    if keys is None:
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
        if isinstance(seed, bool) or not (isinstance(seed, int) and 0 <= seed < 2**32):
            raise ValueError(f"seed must be an integer in [0, 2^32 - 1], got {seed!r}")
        keys = episode_keys(seed, episodes)
    steps = int(env.params.max_steps)
    if starts is not None:
        starts = jnp.asarray(starts, env.params.dtype)
    res = _episodes(env, filt, steps, policy, jnp.asarray(keys), starts)
    return {k: np.asarray(v) for k, v in res.items()}


def summarize_episodes(res: dict[str, np.ndarray]) -> dict:
    """{"success_rate", "episodes", "mean_<metric>" for every other metric} (floats)."""
    n = int(np.asarray(res["success"]).shape[0])
    out = {"success_rate": float(np.mean(res["success"])), "episodes": n}
    for k, v in res.items():
        if k != "success":
            m = float(np.mean(v))
            out[f"mean_{k}"] = m if math.isfinite(m) else float("nan")
    return out
