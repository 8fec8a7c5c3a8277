"""Environments: the paper's low-level waypoint task as a brax Env, plus training wrappers."""

from jaxsat.envs.waypoint import EnvState, WaypointEnv, WaypointParams
from jaxsat.envs.wrappers import FreshAutoResetWrapper, wrap_for_training

__all__ = [
    "EnvState",
    "WaypointEnv",
    "WaypointParams",
    "FreshAutoResetWrapper",
    "wrap_for_training",
]
