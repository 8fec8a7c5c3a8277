"""The inspection runner: a planner on the inspection task, batched over Monte Carlo runs.

    res = run_inspection_batch("sim", policy, make_planner("assign"), runs=64)   # (runs,) arrays
    summary = summarize_inspection(res)       # coverage, coverage_time_s, ... with _min / _max

One jitted program per structure (plant kind, filter passes, planner kind, agent and point
counts): ``jaxsat.inspection.task.run_batch`` over the runs; each run draws its
own starts (and geometry, when ``geometry_spread`` > 0) and noise from its key. The plant, the
filter, the planner's numbers and the task's numbers are jit arguments (data).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import numpy as np

from jaxsat.experiment import controller_for, run_keys
from jaxsat.inspection.hl_export import load_hl_policy
from jaxsat.inspection.planners import PLANNER_NAMES, AssignPlanner, GreedyPlanner
from jaxsat.inspection.task import SUMMARY_METRICS, InspectionParams, run_batch
from jaxsat.loop import ClosedLoop, horizon_steps
from jaxsat.metrics import summarize
from jaxsat.plants.registry import make_plant
from jaxsat.rta import RTAFilter
from jaxsat.rta.presets import rta_params

__all__ = [
    "REPORTED",
    "make_planner",
    "make_inspection_filter",
    "run_inspection_batch",
    "summarize_inspection",
    "check_geometry",
]

#: What ``summarize_inspection`` reports (per metric: mean, sd, min, max, non-finite, runs).
REPORTED = SUMMARY_METRICS


def make_planner(name: str, policy: str | None = None):
    """A planner by name: greedy, assign, or ppo (the trained HL policy: the shipped
    ``hl_ppo`` or an exported folder given as `policy`)."""
    if name == "greedy":
        return GreedyPlanner()
    if name == "assign":
        return AssignPlanner()
    if name == "ppo":
        return load_hl_policy(policy)
    raise ValueError(f"unknown planner {name!r}; planners: {', '.join(PLANNER_NAMES)}")


def make_inspection_filter(plant, preset: str | None = "default"):
    """The RTA filter of an inspection run (None: RTA off), fitted to the plant (robust)."""
    if preset is None:
        return None

    return RTAFilter(rta_params(plant, preset))


def check_geometry(params: InspectionParams, rta) -> None:
    """Refuse an ellipsoid whose points could lie inside the RTA keep-out radius r_c."""
    if rta is None:
        return
    r_c = float(rta.params.r_c)
    low = params.min_semi_axis()
    if low <= r_c + float(params.acceptance):
        raise ValueError(
            f"InspectionParams: the smallest semi-axis (x (1 - geometry_spread)) is {low:g} m; "
            f"every inspection point must lie outside r_c + acceptance = "
            f"{r_c + float(params.acceptance):g} m (raise the semi-axes or lower r_c)"
        )


@functools.partial(jax.jit, static_argnames=("num_steps", "trajectory"))
def _run_batch(loop, planner, params, keys, num_steps, trajectory):
    return run_batch(loop, planner, params, keys, num_steps, trajectory=trajectory)


def run_inspection_batch(
    plant,
    policy,
    planner,
    params: InspectionParams | None = None,
    *,
    rta: Any = "default",
    runs: int = 1,
    seed: int = 0,
    trajectory: bool = False,
    config=None,
) -> dict[str, Any]:
    """`runs` inspection episodes in one jitted program -> numpy arrays (runs, ...).

    plant: a plant or a registry name; policy: the LL policy; planner: a planner object;
    rta: a filter, a preset name (``pure``, ``default``, ``robust``) or None (RTA off).
    With trajectory=True a dict 'trajectory' of (runs, T, ...) arrays is added."""
    params = InspectionParams() if params is None else params
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"run_inspection_batch: runs must be an integer >= 1, got {runs!r}")
    if not (isinstance(seed, int) and 0 <= seed < 2**32):
        raise ValueError(
            f"run_inspection_batch: seed must be an integer in [0, 2^32 - 1], got {seed!r}"
        )
    plant = make_plant(plant) if isinstance(plant, str) else plant
    if isinstance(rta, str):
        rta = make_inspection_filter(plant, rta)
    check_geometry(params, rta)
    config = controller_for(policy, plant, config)
    loop = ClosedLoop(plant, policy=policy, rta=rta, controller=config)
    keys = run_keys(seed, runs)
    num_steps = horizon_steps(float(params.horizon), plant.dt)
    summary, traj = _run_batch(loop, planner, params, keys, num_steps, trajectory)
    out = {k: np.asarray(v) for k, v in summary.items()}
    if traj is not None:
        out["trajectory"] = {k: np.asarray(v) for k, v in traj.items()}
    return out


def summarize_inspection(result: dict[str, Any]) -> dict[str, Any]:
    """Per-metric summaries (``jaxsat.metrics.summarize``) of an inspection batch."""

    return summarize(result, REPORTED)
