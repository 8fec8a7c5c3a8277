"""Environments: the tasks as brax Envs (``make(name, **params)``), plus training wrappers."""

from jaxsat._compat import quiet_brax_import

quiet_brax_import()  # brax's import would print mujoco's "Failed to import warp" to stdout

from jaxsat.envs.docking import DockingEnv, DockingParams  # noqa: E402
from jaxsat.envs.registry import TASK_NAMES, make  # noqa: E402
from jaxsat.envs.safe import ObstacleParams, SafeWaypointEnv  # noqa: E402
from jaxsat.envs.waypoint import EnvState, WaypointEnv, WaypointParams  # noqa: E402
from jaxsat.envs.wrappers import FreshAutoResetWrapper, wrap_for_training  # noqa: E402

__all__ = [
    "make",
    "TASK_NAMES",
    "DockingEnv",
    "DockingParams",
    "EnvState",
    "WaypointEnv",
    "WaypointParams",
    "ObstacleParams",
    "SafeWaypointEnv",
    "FreshAutoResetWrapper",
    "wrap_for_training",
]
