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

from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxsat.envs.episodes import check_policy_task
from jaxsat.loop import ClosedLoop, Controller, horizon_steps
from jaxsat.metrics import summarize as _summarize
from jaxsat.plants.base import Plant
from jaxsat.plants.registry import make_plant as make_preset
from jaxsat.policy import check_policy_constants
from jaxsat.rta import RTAFilter
from jaxsat.rta.presets import rta_params
from jaxsat.rta.zoo import is_zoo_filter, zoo_rta
from jaxsat.scenarios import Scenario
from jaxsat.sharding import pad_batch, padded_size, shard_batch, shard_map_batch
from jaxsat.tasks.waypoints import WaypointTask, run_batch, task_from_arrays

__all__ = [
    "make_plant",
    "make_filter",
    "with_rta_setting",
    "scenario_task",
    "controller_for",
    "run_scenario",
    "summarize",
    "METRICS",
    "REPORTED",
]

#: Metric names of SPEC section 6 / issue 7 (per run; ``summarize`` adds means and SDs); the
#: ``*_certified*`` ones bound the sampled extremes in continuous time (``Plant.envelope``).
METRICS = (
    "targets_reached",
    "time_s",
    "distance_m",
    "delta_v",
    "min_separation_m",
    "min_chief_distance_m",
    "max_speed",
    "min_separation_certified_m",
    "min_chief_distance_certified_m",
    "max_speed_certified",
    "rta_active_fraction",
    "mean_intervention",
)

#: What ``summarize`` reports: METRICS plus the peak speed at tick ends (``max_speed`` is the
#: plant's between-tick envelope; on the CPS plant the tick-end state is the fed-back one).
REPORTED = METRICS + ("max_speed_tick",)


def make_plant(scenario: Scenario, **overrides) -> Plant:
    """The registry preset a scenario names (its agents' ``emulated`` flags for cps); keyword
    overrides replace top-level plant fields (validated)."""
    emulated = tuple(bool(a.emulated) for a in scenario.agents)
    return make_preset(
        scenario.plant, emulated=emulated if scenario.plant == "cps" else None, overrides=overrides
    )


def with_rta_setting(scenario: Scenario, setting: str | None) -> Scenario:
    """The scenario under a command's RTA setting (``jaxsat.rta.zoo.rta_setting``): "off"
    turns its filter off; a preset, a zoo filter name or None keeps it (``make_filter`` takes
    it)."""
    return scenario.replace(rta=False) if setting == "off" else scenario


def make_filter(scenario: Scenario, preset: str | None = None, plant=None, **params):
    """The RTA filter of the scenario (None when its RTA is off): `preset` (default: the
    scenario file's ``[rta_params] preset``, else "default") with the scenario's
    ``[rta_params]`` fields (r_c = keep_out_radius unless set) and keyword overrides; the
    robust preset is fitted to `plant` (default the scenario's) by ``rta_params``. A zoo
    filter name instead of a preset: that zoo filter on the plant's mass, mean motion and
    period (``jaxsat.rta.zoo.zoo_rta``; the scenario's ``[rta_params]`` do not apply)."""
    if not scenario.rta:
        return None
    if is_zoo_filter(preset):
        plant = make_plant(scenario) if plant is None else plant
        return zoo_rta(
            preset,
            mass=float(plant.mass),
            n=float(plant.n),
            dt=float(plant.dt),
            agents=scenario.n_agents,
        )

    name, fields = scenario.rta_settings()
    name = preset or name
    fields = {**fields, **params}
    if name == "robust" and plant is None:
        plant = make_plant(scenario)
    return RTAFilter(rta_params(plant, name, **fields))


def controller_for(policy, plant, config: Controller | None = None) -> Controller:
    """The controller constants to run `policy` with on `plant`: `config`, or (None) the
    policy's own f_c and observation scale (a ``LoadedPolicy`` records them; else the
    defaults). Refuses (ValueError) a policy of another task than the waypoint task
    (``jaxsat.envs.episodes.check_policy_task``) or trained with another f_c, observation
    scale, mass or control period than these and the plant's."""
    check_policy_task(policy, "waypoint")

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


def run_keys(seed: int, runs: int) -> jax.Array:
    """The Monte Carlo keys of `runs` runs from `seed` (runs, 2): run i's key is row i."""
    return jax.random.split(jax.random.PRNGKey(seed), runs)


def _run_batch_program(
    loop: ClosedLoop, task: WaypointTask, keys, num_steps, trajectory, mesh=None
):
    def batch(keys, loop, task):
        return run_batch(loop, task, keys, num_steps, trajectory)

    if mesh is not None:  # each device runs its slice of the runs (see jaxsat.sharding)
        batch = shard_map_batch(batch, mesh, n_batched=1, n_replicated=2)
    return batch(keys, loop, task)


_STATIC = ("num_steps", "trajectory", "mesh")
#: One program per (plant, filter, policy, task shape, run count).
_run_batch = jax.jit(_run_batch_program, static_argnames=_STATIC)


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
    default ``make_filter(scenario, plant=plant)`` (a robust filter fitted to the plant
    run, not the scenario's default). Returns numpy arrays: each name of METRICS (runs,),
    per-agent arrays, and with trajectory=True a dict 'trajectory' of (runs, T, ...) arrays
    up to the last tick any run took (a run's ticks after its own end repeat its last one,
    with "running" False). The metrics are those of trajectory=False (to rounding).
    mesh: a ``jaxsat.sharding.batch_mesh()`` to split the runs over its devices (the batch is
    padded to a multiple of the device count; results are the same as unsharded).
    config: the controller constants (default: the policy's, see ``controller_for``).
    """
    if runs < 1:
        raise ValueError(f"run_scenario: runs must be >= 1, got {runs}")
    if keys is None and (
        isinstance(seed, bool) or not (isinstance(seed, int) and 0 <= seed < 2**32)
    ):
        raise ValueError(f"run_scenario: seed must be an integer in [0, 2^32 - 1], got {seed!r}")
    plant = make_plant(scenario) if plant is None else plant
    rta = make_filter(scenario, plant=plant) if (rta is None and scenario.rta) else rta
    config = controller_for(policy, plant, config)
    if keys is None:
        keys = run_keys(seed, runs)
    num_steps = horizon_steps(scenario.horizon_s, plant.dt)
    n_keys = keys.shape[0]
    if mesh is not None:
        keys = shard_batch(pad_batch(np.asarray(keys), padded_size(n_keys, mesh)), mesh)
    loop = ClosedLoop(plant, policy=policy, rta=rta, controller=config)
    summary, traj = _run_batch(
        loop, scenario_task(scenario), keys, num_steps=num_steps, trajectory=trajectory, mesh=mesh
    )
    out = {k: np.asarray(v)[:n_keys] for k, v in summary.items()}
    if traj is not None:  # up to the last tick any run took
        ran = np.asarray(traj["running"])[:n_keys].any(axis=(0, 2))
        T = int(np.nonzero(ran)[0].max()) + 1 if ran.any() else 1
        out["trajectory"] = {k: np.asarray(v)[:n_keys, :T] for k, v in traj.items()}
    return out


def run_scenario_drawn(
    scenario: Scenario, policy, *, runs: int, figure_runs: int, seed: int = 0, **kw
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``run_scenario`` for a table and a figure: (result of `runs` runs, result of its first
    min(runs, figure_runs) runs with their trajectories). When every run is drawn this is one
    program and one pass (the result carries the trajectories); else the drawn runs are run
    again with the same keys (the same runs). Keywords go to ``run_scenario``."""
    if runs <= figure_runs:
        res = run_scenario(scenario, policy, runs=runs, seed=seed, trajectory=True, **kw)
        return {k: v for k, v in res.items() if k != "trajectory"}, res
    res = run_scenario(scenario, policy, runs=runs, seed=seed, **kw)
    keys = run_keys(seed, runs)[:figure_runs]
    return res, run_scenario(scenario, policy, keys=keys, trajectory=True, **kw)


def summarize(result: dict[str, Any], names=REPORTED) -> dict[str, Any]:
    """Per-metric mean, sd, min, max, non-finite and run counts: ``jaxsat.metrics.summarize``."""

    return _summarize(result, names)
