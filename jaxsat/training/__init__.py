"""Brax PPO training of the low-level waypoint policy: presets, run directories, checkpoints.

``jaxsat.training.config`` (``PPOConfig``, ``PRESETS``, ``get_preset``),
``jaxsat.training.rundir`` (run-directory checks, ``RunError``), ``jaxsat.training.ppo``
(``train_ppo``) and ``jaxsat.training.checkpoints`` (orbax checkpoints, ``export_policy``,
``load_policy``, ``LoadedPolicy``) import jax and brax only when called.
"""

from jaxsat.training.checkpoints import (
    CheckpointError,
    LoadedPolicy,
    check_policy_constants,
    export_policy,
    load_policy,
)
from jaxsat.training.config import PRESETS, PPOConfig, get_preset
from jaxsat.training.ppo import train_ppo
from jaxsat.training.rundir import RunError

__all__ = [
    "CheckpointError",
    "LoadedPolicy",
    "PPOConfig",
    "PRESETS",
    "RunError",
    "check_policy_constants",
    "export_policy",
    "get_preset",
    "load_policy",
    "train_ppo",
]
