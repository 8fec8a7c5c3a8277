"""Scenario runner: policy -> RTA filter -> plant, with waypoint sequencing, batched over runs.

    result = run_scenario(scenario, policy, runs=16, seed=0)           # summaries (R,)
    result = run_scenario(scenario, policy, runs=1, trajectory=True)   # + per-step arrays

One jitted program per (scenario, plant, filter, policy): a ``vmap`` over Monte Carlo runs (each
run its own key for every noise source: timing jitter, lab disturbances, motion capture) of a
loop over policy ticks. Per agent: the HL planner hands out the next waypoint when the agent is
within the acceptance radius, or when the current waypoint task times out (a missed target).
A finished agent keeps station at its last waypoint (still an obstacle for the others) and stops
accumulating metrics.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.plants.base import Plant
from jaxsat.scenarios import Scenario

__all__ = [
    "RunConfig",
    "make_plant",
    "make_filter",
    "run_scenario",
    "scenario_program",
    "METRICS",
]

#: Metric names of SPEC section 6 / issue 7 (per run; ``summarize`` adds means and SDs).
METRICS = (
    "targets_reached",
    "time_s",
    "distance_m",
    "delta_v",
    "min_separation_m",
    "min_chief_distance_m",
    "max_speed",
    "rta_active_fraction",
    "mean_intervention",
)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Controller-side constants shared by every plant (the training env's conventions)."""

    f_c: float = 1.0  # N, thrust per unit action
    obs_position_scale: float = 1000.0  # m, as in WaypointEnv's observation

    def __post_init__(self):
        for f in ("f_c", "obs_position_scale"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"RunConfig.{f} must be a finite number > 0, got {v!r}")


def _sim_timing():
    from jaxsat.plants.timing import Timing

    return Timing(substep=0.1, period=1.0, jitter=0.1, latency=0.1)


#: LINCS SIM control timing used by the "sim" and "cps" scenarios: the plant integrates at
#: 0.1 s, the policy is queried every 1 s +- 0.1 s (uniform) and its action takes effect 0.1 s
#: after the observation. The paper gives no numbers; these are assumptions (docs/sim_plant.md).
SIM_TIMING = _sim_timing()


def make_plant(scenario: Scenario, **overrides) -> Plant:
    """The plant a scenario names, with its defaults (keyword overrides go to its constructor)."""
    if scenario.plant == "cw":
        from jaxsat.plants.cw import CWPlant

        return CWPlant(**overrides)
    if scenario.plant == "sim":
        from jaxsat.plants.j2 import J2Plant

        return J2Plant(**({"timing": SIM_TIMING} | overrides))
    if scenario.plant == "cps":
        from jaxsat.plants.cps import CPSPlant
        from jaxsat.plants.j2 import J2Plant

        inner = overrides.pop("inner", None) or J2Plant(timing=SIM_TIMING)
        emulated = tuple(bool(a.emulated) for a in scenario.agents)
        return CPSPlant(inner=inner, emulated=overrides.pop("emulated", emulated), **overrides)
    raise ValueError(f"unknown plant {scenario.plant!r}")


def make_filter(scenario: Scenario, **params):
    """The RTA filter of the scenario (None when its RTA is off)."""
    if not scenario.rta:
        return None
    from jaxsat.rta import RTAFilter, RTAParams

    return RTAFilter(RTAParams(**params))


def _pairwise_min(pos):
    """Min agent-agent distance over pairs (A,3) -> () (inf for a single agent)."""
    A = pos.shape[0]
    if A < 2:
        return jnp.asarray(jnp.inf, pos.dtype)
    d = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1)
    d = jnp.where(jnp.eye(A, dtype=bool), jnp.inf, d)
    return d.min()


def scenario_program(plant, policy, rta, config, num_steps, trajectory, n_wp, start, wps, tmo, acc):
    """One Monte Carlo run as a pure function ``run(key) -> (summary, trajectory or None)``.

    start (A,3) and wps (A,W,3) m, tmo and acc (s, m) may be traced; plant, policy, rta,
    config, num_steps, trajectory and n_wp (per-agent waypoint counts) are static. Not jitted:
    ``_run_batch`` vmaps it, ``jaxsat.sweep`` also maps start/wps and filter gains per run.
    """
    A = start.shape[0]
    n_wp_arr = jnp.asarray(n_wp, jnp.int32)
    f64 = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32

    def one_run(key):
        k_init, key = jax.random.split(key)
        rel0 = jnp.concatenate([start, jnp.zeros_like(start)], axis=-1)
        ps = plant.init(rel0, k_init)
        zA = jnp.zeros(A, f64)
        carry = {
            "ps": ps,
            "key": key,
            "idx": jnp.zeros(A, jnp.int32),
            "wp_time": zA,
            "running": jnp.ones(A, bool),
            "targets": jnp.zeros(A, jnp.int32),
            "finish": zA,
            "distance": zA,
            "delta_v": zA,
            "max_speed": jnp.zeros((), f64),
            "min_sep": jnp.asarray(jnp.inf, f64),
            "min_chief": jnp.asarray(jnp.inf, f64),
            "rta_active": zA,
            "intervention": zA,
            "agent_steps": zA,
            "acc": jnp.zeros((A, 3), f64),
            "step": jnp.zeros((), jnp.int32),
        }
        true0 = plant.true_state(ps).astype(f64)
        carry["min_sep"] = _pairwise_min(true0[:, :3])
        carry["min_chief"] = jnp.linalg.norm(true0[:, :3], axis=-1).min()
        return carry

    def tick(c):
        ps, running = c["ps"], c["running"]
        obs = plant.observe(ps).astype(f64)
        true_prev = plant.true_state(ps).astype(f64)
        wp = wps[jnp.arange(A), jnp.minimum(c["idx"], n_wp_arr - 1)]
        pobs = jnp.concatenate([(obs[:, :3] - wp) / config.obs_position_scale, obs[:, 3:]], -1)
        action = jnp.clip(jnp.asarray(policy(pobs.astype(jnp.float32)), f64), -1.0, 1.0)
        nominal = action * config.f_c
        if rta is not None:
            applied, info = rta(obs, c["acc"], nominal, plant.n)
            active = info.active.astype(f64)
            interv = info.intervention.astype(f64)
        else:
            applied, active, interv = nominal, jnp.zeros(A, f64), jnp.zeros(A, f64)
        key, k_step = jax.random.split(c["key"])
        t_prev = plant.elapsed(ps)
        ps2 = plant.step(ps, applied.astype(true_prev.dtype), k_step)
        dt_tick = (plant.elapsed(ps2) - t_prev).astype(f64)
        true2 = plant.true_state(ps2).astype(f64)
        obs2 = plant.observe(ps2).astype(f64)

        run_f = running.astype(f64)
        err = jnp.linalg.norm(obs2[:, :3] - wp, axis=-1)
        reached = running & (err < acc)
        wp_time = c["wp_time"] + dt_tick
        timeout = running & ~reached & (wp_time >= tmo - 1e-9)
        advance = reached | timeout
        idx = c["idx"] + advance.astype(jnp.int32)
        finished_now = running & (idx >= n_wp_arr)
        t2 = plant.elapsed(ps2).astype(f64)
        nc = dict(c)
        nc.update(
            ps=ps2,
            key=key,
            idx=idx,
            wp_time=jnp.where(advance, 0.0, wp_time),
            running=running & ~finished_now,
            targets=c["targets"] + reached.astype(jnp.int32),
            finish=jnp.where(finished_now, t2, c["finish"]),
            distance=c["distance"]
            + run_f * jnp.linalg.norm(true2[:, :3] - true_prev[:, :3], axis=-1),
            delta_v=c["delta_v"] + run_f * jnp.linalg.norm(applied, axis=-1) / plant.mass * dt_tick,
            max_speed=jnp.maximum(
                c["max_speed"],
                jnp.max(jnp.where(running, jnp.linalg.norm(true2[:, 3:], axis=-1), 0)),
            ),
            min_sep=jnp.minimum(c["min_sep"], _pairwise_min(true2[:, :3])),
            min_chief=jnp.minimum(c["min_chief"], jnp.linalg.norm(true2[:, :3], axis=-1).min()),
            rta_active=c["rta_active"] + run_f * active,
            intervention=c["intervention"] + run_f * interv,
            agent_steps=c["agent_steps"] + run_f,
            acc=(obs2[:, 3:] - obs[:, 3:]) / jnp.maximum(dt_tick, 1e-9),
            step=c["step"] + 1,
        )
        out = None
        if trajectory:
            out = {
                "t": t2,
                "true": true2,
                "obs": obs2,
                "waypoint": wp,
                "nominal": nominal,
                "applied": applied,
                "rta_active": active,
                "intervention": interv,
                "running": running,
            }
        return nc, out

    def summarize(c):
        steps = jnp.maximum(c["agent_steps"].sum(), 1.0)
        return {
            "targets_reached": c["targets"].sum(),
            "time_s": c["finish"].max(),
            "distance_m": c["distance"].sum(),
            "delta_v": c["delta_v"].sum(),
            "min_separation_m": c["min_sep"],
            "min_chief_distance_m": c["min_chief"],
            "max_speed": c["max_speed"],
            "rta_active_fraction": c["rta_active"].sum() / steps,
            "mean_intervention": c["intervention"].sum() / steps,
            "per_agent_targets": c["targets"],
            "per_agent_time_s": c["finish"],
            "per_agent_distance_m": c["distance"],
            "per_agent_delta_v": c["delta_v"],
        }

    def run(key):
        c = one_run(key)
        if trajectory:
            c, traj = jax.lax.scan(lambda c, _: tick(c), c, None, length=num_steps)
            return summarize(c), traj
        c = jax.lax.while_loop(
            lambda c: jnp.any(c["running"]) & (c["step"] < num_steps), lambda c: tick(c)[0], c
        )
        return summarize(c), None

    return run


@functools.partial(
    jax.jit,
    static_argnames=("plant", "policy", "rta", "config", "num_steps", "trajectory", "n_wp", "mesh"),
)
def _run_batch(
    plant, policy, rta, config, num_steps, trajectory, n_wp, start, wps, keys, tmo, acc, mesh=None
):
    def batch(keys, start, wps, tmo, acc):
        run = scenario_program(
            plant, policy, rta, config, num_steps, trajectory, n_wp, start, wps, tmo, acc
        )
        return jax.vmap(run)(keys)

    if mesh is not None:  # each device runs its slice of the runs (see jaxsat.sharding)
        from jaxsat.sharding import shard_map_batch

        batch = shard_map_batch(batch, mesh, n_batched=1, n_replicated=4)
    return batch(keys, start, wps, jnp.asarray(tmo), jnp.asarray(acc))


def run_scenario(
    scenario: Scenario,
    policy: Callable[[jax.Array], jax.Array],
    *,
    runs: int = 1,
    seed: int = 0,
    plant: Plant | None = None,
    rta: Any = None,
    config: RunConfig = RunConfig(),
    trajectory: bool = False,
    keys: jax.Array | None = None,
    mesh: Any = None,
) -> dict[str, Any]:
    """Run a scenario `runs` times (Monte Carlo over every noise source) in one jitted program.

    policy: obs (A, 6) float32 -> action (A, 3) in [-1, 1]; plant: default ``make_plant``;
    rta: a filter ``(rel (A,6), acc (A,3), nominal (A,3) N, n) -> (thrust (A,3), info)`` with
    ``info.active`` and ``info.intervention`` (A,) (``jaxsat.rta.RTAInfo``),
    default ``make_filter(scenario)``. Returns numpy arrays: each name of METRICS (runs,),
    per-agent arrays, and with trajectory=True a dict 'trajectory' of (runs, T, ...) arrays.
    mesh: a ``jaxsat.sharding.batch_mesh()`` to split the runs over its devices (the batch is
    padded to a multiple of the device count; results are the same as unsharded).
    """
    if runs < 1:
        raise ValueError(f"run_scenario: runs must be >= 1, got {runs}")
    plant = make_plant(scenario) if plant is None else plant
    rta = make_filter(scenario) if (rta is None and scenario.rta) else rta
    arr = scenario.arrays()
    if keys is None:
        keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    # Policy ticks may be shorter than dt (timing jitter): leave 25% headroom.
    num_steps = int(math.ceil(scenario.horizon_s / plant.dt * 1.25)) + 10
    n_keys = keys.shape[0]
    if mesh is not None:
        from jaxsat.sharding import pad_batch, padded_size, shard_batch

        keys = shard_batch(pad_batch(np.asarray(keys), padded_size(n_keys, mesh)), mesh)
    summary, traj = _run_batch(
        plant,
        policy,
        rta,
        config,
        num_steps,
        trajectory,
        tuple(int(v) for v in arr["n_waypoints"]),
        jnp.asarray(arr["start"]),
        jnp.asarray(arr["waypoints"]),
        keys,
        scenario.waypoint_timeout,
        scenario.acceptance_radius,
        mesh=mesh,
    )
    out = {k: np.asarray(v)[:n_keys] for k, v in summary.items()}
    if traj is not None:
        out["trajectory"] = {k: np.asarray(v)[:n_keys] for k, v in traj.items()}
    return out


def summarize(result: dict[str, Any], names=METRICS) -> dict[str, float | None]:
    """Means and SDs over runs: {name: mean, name_sd: sd, 'runs': R}; non-finite -> None."""
    out: dict[str, float | None] = {}
    for k in names:
        v = np.asarray(result[k], np.float64)
        finite = bool(np.all(np.isfinite(v)))
        out[k] = float(np.mean(v)) if finite else None
        out[f"{k}_sd"] = float(np.std(v)) if finite else None
    out["runs"] = int(np.asarray(result[names[0]]).shape[0])
    return out
