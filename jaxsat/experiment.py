"""Scenario runner: a scenario's waypoint task on the closed loop, batched over Monte Carlo runs.

    result = run_scenario(scenario, policy, runs=16, seed=0)           # summaries (R,)
    result = run_scenario(scenario, policy, runs=1, trajectory=True)   # + per-step arrays

One jitted program per structure (plant kind and modes, filter passes, policy, agent and
waypoint counts): a ``vmap`` over runs (each run its own key for every noise source: timing
jitter, lab disturbances, motion capture) of ``jaxsat.tasks.waypoints.run_task``. The plant, the
filter, the controller constants and the task's numbers are jit arguments (data): other values
reuse the compiled program. Plants come from the one registry (``jaxsat.plants.registry``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxsat.loop import ClosedLoop, Controller, horizon_steps
from jaxsat.plants.base import Plant
from jaxsat.plants.registry import make_plant as make_preset
from jaxsat.scenarios import Scenario
from jaxsat.tasks.waypoints import WaypointTask, run_task, task_from_arrays

__all__ = [
    "RunConfig",
    "make_plant",
    "make_filter",
    "scenario_task",
    "controller_for",
    "run_scenario",
    "summarize",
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

#: Controller-side constants shared by every plant (kept under its former name).
RunConfig = Controller


def make_plant(scenario: Scenario, **overrides) -> Plant:
    """The registry preset a scenario names (its agents' ``emulated`` flags for cps); keyword
    overrides replace top-level plant fields (validated)."""
    emulated = tuple(bool(a.emulated) for a in scenario.agents)
    return make_preset(
        scenario.plant, emulated=emulated if scenario.plant == "cps" else None, overrides=overrides
    )


def make_filter(scenario: Scenario, **params):
    """The RTA filter of the scenario (None when its RTA is off): ``scenario.rta_params()``
    (its ``[rta_params]``, r_c = keep_out_radius by default) with keyword overrides."""
    if not scenario.rta:
        return None
    from jaxsat.rta import RTAFilter

    base = scenario.rta_params()
    return RTAFilter(dataclasses.replace(base, **params) if params else base)


def controller_for(policy, plant, config: Controller | None = None) -> Controller:
    """The controller constants to run `policy` with on `plant`: `config`, or (None) the
    policy's own f_c and observation scale (a ``LoadedPolicy`` records them; else the
    defaults). Refuses (ValueError) a policy trained with another f_c, observation scale,
    mass or control period than these and the plant's."""
    from jaxsat.training.policy import check_policy_constants

    trained = getattr(policy, "controller", None)
    if config is None:
        config = (
            Controller()
            if trained is None
            else Controller(f_c=trained.f_c, obs_position_scale=trained.obs_position_scale)
        )
    check_policy_constants(
        policy,
        f_c=config.f_c,
        mass=float(plant.mass),
        dt=float(plant.dt),
        obs_position_scale=config.obs_position_scale,
    )
    return config


def scenario_task(scenario: Scenario) -> WaypointTask:
    """The scenario's waypoint task (float64 arrays; counts static)."""
    arr = scenario.arrays()
    return task_from_arrays(
        np.asarray(arr["start"], np.float64),
        np.asarray(arr["waypoints"], np.float64),
        arr["n_waypoints"],
        np.float64(scenario.waypoint_timeout),
        np.float64(scenario.acceptance_radius),
        None if "start_velocity" not in arr else np.asarray(arr["start_velocity"], np.float64),
    )


@functools.partial(jax.jit, static_argnames=("num_steps", "trajectory", "mesh"))
def _run_batch(loop: ClosedLoop, task: WaypointTask, keys, num_steps, trajectory, mesh=None):
    def batch(keys, loop, task):
        return jax.vmap(lambda k: run_task(loop, task, k, num_steps, trajectory))(keys)

    if mesh is not None:  # each device runs its slice of the runs (see jaxsat.sharding)
        from jaxsat.sharding import shard_map_batch

        batch = shard_map_batch(batch, mesh, n_batched=1, n_replicated=2)
    return batch(keys, loop, task)


def run_scenario(
    scenario: Scenario,
    policy: Callable[[jax.Array], jax.Array],
    *,
    runs: int = 1,
    seed: int = 0,
    plant: Plant | None = None,
    rta: Any = None,
    config: Controller | None = None,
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
    config: the controller constants (default: the policy's, see ``controller_for``).
    """
    if runs < 1:
        raise ValueError(f"run_scenario: runs must be >= 1, got {runs}")
    if keys is None and not (isinstance(seed, int) and 0 <= seed < 2**32):
        raise ValueError(f"run_scenario: seed must be an integer in [0, 2^32 - 1], got {seed!r}")
    plant = make_plant(scenario) if plant is None else plant
    rta = make_filter(scenario) if (rta is None and scenario.rta) else rta
    config = controller_for(policy, plant, config)
    if keys is None:
        keys = jax.random.split(jax.random.PRNGKey(seed), runs)
    num_steps = horizon_steps(scenario.horizon_s, plant.dt)
    n_keys = keys.shape[0]
    if mesh is not None:
        from jaxsat.sharding import pad_batch, padded_size, shard_batch

        keys = shard_batch(pad_batch(np.asarray(keys), padded_size(n_keys, mesh)), mesh)
    loop = ClosedLoop(plant, policy=policy, rta=rta, controller=config)
    summary, traj = _run_batch(
        loop, scenario_task(scenario), keys, num_steps, trajectory, mesh=mesh
    )
    out = {k: np.asarray(v)[:n_keys] for k, v in summary.items()}
    if traj is not None:
        out["trajectory"] = {k: np.asarray(v)[:n_keys] for k, v in traj.items()}
    return out


def summarize(result: dict[str, Any], names=METRICS) -> dict[str, Any]:
    """Per-metric mean, sd, min, max, non-finite and run counts: ``jaxsat.metrics.summarize``."""
    from jaxsat.metrics import summarize as _summarize

    return _summarize(result, names)
