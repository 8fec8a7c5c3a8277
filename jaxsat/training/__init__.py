"""Brax PPO training of the low-level waypoint policy: presets, checkpoints, export.

``jaxsat.training.ppo`` (presets, ``train_ppo``) and ``jaxsat.training.checkpoints``
(orbax checkpoints, ``export_policy``, ``load_policy``) import brax only when called.
"""

from jaxsat.training.checkpoints import CheckpointError, export_policy, load_policy
from jaxsat.training.ppo import PRESETS, PPOConfig, RunError, get_preset, train_ppo

__all__ = [
    "CheckpointError",
    "PPOConfig",
    "PRESETS",
    "RunError",
    "export_policy",
    "get_preset",
    "load_policy",
    "train_ppo",
]
