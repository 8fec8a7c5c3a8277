"""Tasks on the closed-loop core: waypoint sequencing (the paper's experiments)."""

from jaxsat.tasks.waypoints import WaypointTask, run_task, task_from_arrays

__all__ = ["WaypointTask", "run_task", "task_from_arrays"]
