"""The training and eval envs of a registered task (``train.py --task NAME``), and its filter.

A task's env is ``jaxsat.envs.registry.TASKS[name].factory(params)``, the same for training
and evals. With ``config.rta`` a zoo filter (``jaxsat.rta.zoo``, one of
``ZOO_RTA_CHOICES``) sits between the policy and the plant in both: the closed loop's
``rta`` is ``ZooRTA(zoo.make(name, m=plant.mass, n=plant.n), step_size=plant.dt)``. PPO trains
the log-probability of the policy's proposed action; the plant executes the filtered one and
the task's reward sees the filtered thrust (the waypoint pipeline's convention,
``jaxsat.training.envs``).

The waypoint pipeline's training-env options (training noise, domain randomization, the
paper's filter presets, moving obstacles, the intervention penalty) belong to its
``WaypointEnv`` and are refused here (``task_config_error``).
"""

from __future__ import annotations

import copy
import dataclasses

from jaxsat.envs.registry import TASKS
from jaxsat.rta import zoo
from jaxsat.rta.zoo.adapter import ZooRTA
from jaxsat.training.config import PPOConfig, task_config_error

__all__ = ["task_envs", "with_zoo_rta"]


def with_zoo_rta(env, name: str):
    """A copy of task env ``env`` whose closed loop filters every action through zoo filter
    ``name``, built with the env's plant's mass (kg), mean motion (rad/s) and step (s)."""
    plant = env.plant
    filt = ZooRTA(zoo.make(name, m=float(plant.mass), n=float(plant.n)), step_size=plant.dt)
    out = copy.copy(env)
    out.loop = dataclasses.replace(env.loop, rta=filt)
    return out


def task_envs(task: str, config: PPOConfig, env_params):
    """(training env, eval env) of task ``task`` with its parameters ``env_params`` (module
    docstring); ValueError when the config asks for a waypoint-only option."""
    if (msg := task_config_error(task, config)) is not None:
        raise ValueError(msg)
    env = TASKS[task].factory(env_params)
    if config.rta != "off":
        env = with_zoo_rta(env, config.rta)
    return env, env
