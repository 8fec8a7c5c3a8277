"""Brax PPO training of the low-level waypoint policy and of the HL inspection planner.

``config`` (``PPOConfig``, ``PRESETS``), ``rundir`` (run directories, resume), ``ppo``
(``train_ppo``), ``checkpoints`` (orbax checkpoints, ``export_policy``, ``load_policy``),
``inference`` (the policy built from weights), ``envs`` (the training env of a config),
``warmstart`` and ``hl_ppo``. Import the module that defines a name; this package imports
nothing, so ``train.py --help`` loads no jax.
"""
