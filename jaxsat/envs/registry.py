"""The task registry, defined once: ``jaxsat.envs.make(name, **params)`` -> brax Env.

    env = make("docking")                              # safe-autonomy-sims Docking-v0
    env = make("docking", peer_compatible=True)        # step for step the peer's
    env = make("waypoint", success_radius=15.0)        # the paper's low-level task
    env = make("multi-docking", num_deputies=3)        # PettingZoo: jaxsat.pettingzoo
    env = make("inspection")                           # safe-autonomy-sims Inspection-v0
    env = make("multi-inspection", num_deputies=3)     # shared point pool, PettingZoo

``params`` are the fields of the task's parameter dataclass (validated there). Adding a task:
its module in ``jaxsat/envs/`` plus one entry in ``TASKS``; a ``gym_id`` makes it a gymnasium
environment too (``jaxsat.gym.register_envs``), which needs the adapter hooks
``observation_bounds``, ``start_from_options`` (-> ``reset_to``'s arguments before the key),
``end_flags``, ``episode_info`` and ``render_positions`` (``WaypointEnv``, ``DockingEnv``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from brax.envs.base import Env

from jaxsat.envs.docking import DockingEnv, DockingParams
from jaxsat.envs.inspection import (
    InspectionEnv,
    InspectionTaskParams,
    WeightedInspectionEnv,
    WeightedInspectionParams,
)
from jaxsat.envs.multi_inspection import MultiInspectionEnv, MultiInspectionParams
from jaxsat.envs.multidocking import MultiDockingEnv, MultiDockingParams
from jaxsat.envs.waypoint import WaypointEnv, WaypointParams

__all__ = ["Task", "TASKS", "TASK_NAMES", "make", "task_params"]


@dataclasses.dataclass(frozen=True)
class Task:
    """A registered task: description, parameter dataclass, env factory, gymnasium id."""

    description: str
    params: type
    factory: Callable[[Any], Env]
    gym_id: str | None = None


TASKS: dict[str, Task] = {
    "waypoint": Task(
        "the paper's low-level point-to-point task (SPEC section 4), CW plant",
        WaypointParams,
        WaypointEnv,
        "jaxsat/Waypoint-v0",
    ),
    "docking": Task(
        "3D CW docking, safe-autonomy-sims 4.2.3 Docking-v0 (docs/tasks.md)",
        DockingParams,
        DockingEnv,
        "jaxsat/Docking-v0",
    ),
    "multi-docking": Task(
        "N-deputy CW docking with deputy collisions, safe-autonomy-sims MultiDocking-v0",
        MultiDockingParams,
        MultiDockingEnv,
    ),
    "inspection": Task(
        "translational inspection of 100 points, safe-autonomy-sims 4.2.3 Inspection-v0",
        InspectionTaskParams,
        InspectionEnv,
        "jaxsat/Inspection-v0",
    ),
    "weighted-inspection": Task(
        "weighted inspection (priority vector), safe-autonomy-sims WeightedInspection-v0",
        WeightedInspectionParams,
        WeightedInspectionEnv,
        "jaxsat/WeightedInspection-v0",
    ),
    "multi-inspection": Task(
        "N-deputy inspection of one shared point pool, deputy collision 10 m",
        MultiInspectionParams,
        MultiInspectionEnv,
    ),
}
TASK_NAMES = tuple(TASKS)


def task_params(name: str, **params):
    """The parameter dataclass of task `name` with `params` (validated); ValueError names an
    unknown task or field and lists the allowed ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; tasks: {', '.join(TASK_NAMES)}")
    cls = TASKS[name].params
    fields = [f.name for f in dataclasses.fields(cls) if f.init]
    bad = sorted(set(params) - set(fields))
    if bad:
        raise ValueError(
            f"task {name!r} has no parameter {', '.join(bad)}; parameters: {', '.join(fields)}"
        )
    return cls(**params)


def make(name: str, **params) -> Env:
    """The brax Env of task `name` (``TASKS``) with parameters `params`."""
    p = task_params(name, **params)  # validates the name first
    return TASKS[name].factory(p)
