"""Closing starts: waypoint tasks whose agents start moving at each other or at the chief
(the robust RTA filter's recoverable-start checks, docs/rta.md).

    tasks = closing_tasks(gap=61.0)     # name -> WaypointTask

- ``pair_x``, ``pair_diag``, ``pair_z``: two agents ``gap`` m apart closing head-on at
  ``speed`` m/s each (along x, along (1, 1, 1), along z), centred at (0, 200, 0) m, each
  heading for a waypoint 250 m beyond the other's start;
- ``chief``: one agent ``gap - 1`` m from the chief closing at ``speed`` m/s, its waypoint
  300 m beyond the chief;
- ``three``: three agents on a circle about (0, 200, 0) in the x-y plane, ``gap`` m apart
  pairwise, converging on the centre at ``speed`` m/s, each heading 250 m past it.

Every start is recoverable: braking at 1 m/s^2 per axis (each agent along its own velocity)
keeps every separation above 50 m (pairs: gap - v^2 = gap - 9 m at 3 m/s).
"""

from __future__ import annotations

import numpy as np

from jaxsat.constants import ACCEPTANCE_RADIUS, WAYPOINT_TIMEOUT
from jaxsat.tasks.waypoints import WaypointTask, task_from_arrays

__all__ = ["CLOSING_NAMES", "closing_tasks"]

CLOSING_NAMES = ("pair_x", "pair_diag", "pair_z", "chief", "three")
_CENTRE = np.array([0.0, 200.0, 0.0])


def _task(starts, dirs, speed, beyond, timeout, acceptance):
    starts = np.asarray(starts, np.float64)
    dirs = np.asarray(dirs, np.float64)
    dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    wps = starts + beyond * dirs
    return task_from_arrays(
        starts, wps[:, None, :], np.ones(len(starts), int), timeout, acceptance, speed * dirs
    )


def closing_tasks(
    gap: float = 61.0,
    speed: float = 3.0,
    timeout: float = WAYPOINT_TIMEOUT,
    acceptance: float = ACCEPTANCE_RADIUS,
) -> dict[str, WaypointTask]:
    """The closing-start tasks (module docstring) -> {name: WaypointTask} (float64 leaves)."""
    out = {}
    for name, axis in (("pair_x", (1, 0, 0)), ("pair_diag", (1, 1, 1)), ("pair_z", (0, 0, 1))):
        e = np.asarray(axis, float) / np.linalg.norm(axis)
        starts = [_CENTRE - 0.5 * gap * e, _CENTRE + 0.5 * gap * e]
        out[name] = _task(starts, [e, -e], speed, gap + 250.0, timeout, acceptance)
    out["chief"] = _task([[-(gap - 1.0), 0.0, 0.0]], [[1.0, 0, 0]], speed, gap + 299.0,
                         timeout, acceptance)  # fmt: skip
    radius = gap / np.sqrt(3.0)
    ang = np.deg2rad([90.0, 210.0, 330.0])
    rim = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], -1)
    out["three"] = _task(_CENTRE + radius * rim, -rim, speed, radius + 250.0, timeout, acceptance)
    return out
