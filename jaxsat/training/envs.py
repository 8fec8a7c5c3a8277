"""The training and eval envs a PPOConfig asks for (``train_ppo``'s environments).

Training plant, inside out:

1. CW (the env's default), or with ``randomize`` the emulated lab of the "cps" preset at
   ``TRAIN_LAB_RATE`` inside a ``RandomizedPlant`` drawing ``RANDOMIZATION`` per episode
   (``jaxsat.plants.registry``: timing jitter and latency, gusts, tracking gains, capture
   noise);
2. a ``NoisyPlant`` when the config asks for training-time observation/process noise;
3. with ``rta`` on, ``SafeWaypointEnv``: the RTA filter preset (the robust one fitted by
   ``jaxsat.rta.presets.rta_params`` to the plant's timing, or with ``rta_fit = "sim"`` to the
   SIM plant's latency and jitter, where it is evaluated) between the policy and the plant,
   ``rta_obstacles`` other deputies on random crossing paths and the intervention penalty
   ``rta_penalty``.

The eval env (brax's evals during training) is noise-free CW; with the filter on it keeps the
filter and the obstacles (its ``eval/episode_rta_active`` counts filtered steps per episode).
"""

from __future__ import annotations

from jaxsat.envs import ObstacleParams, SafeWaypointEnv, WaypointEnv
from jaxsat.plants import NoisyPlant
from jaxsat.plants.registry import SIM_TIMING, TRAIN_LAB_RATE, make_plant, randomized_plant
from jaxsat.rta import RTAFilter
from jaxsat.rta.presets import rta_params

__all__ = ["training_envs", "training_plant"]


def training_plant(config, env_params):
    """The plant the training env steps (before the filter), per the config."""

    if config.randomize:
        plant = randomized_plant("cps", overrides={"lab_rate": TRAIN_LAB_RATE})
    else:
        over = {"n": env_params.n, "dt": env_params.dt, "mass": env_params.mass}
        plant = make_plant("cw", overrides={**over, "dtype": env_params.dtype})
    if config.train_accel_noise or config.train_pos_noise or config.train_vel_noise:
        plant = NoisyPlant(
            inner=plant,
            accel_std=config.train_accel_noise,
            pos_std=config.train_pos_noise,
            vel_std=config.train_vel_noise,
        )
    return plant


def _safe_env(config, env_params, plant):

    fit = {}
    if config.rta_fit == "sim":
        fit = {"latency": SIM_TIMING.latency, "jitter": SIM_TIMING.jitter}
    return SafeWaypointEnv(
        env_params,
        plant,
        rta=RTAFilter(rta_params(plant, config.rta, **fit)),
        penalty=config.rta_penalty,
        obstacles=ObstacleParams(count=config.rta_obstacles),
    )


def training_envs(config, env_params):
    """(training env, eval env) for a PPOConfig and WaypointParams (module docstring)."""

    eval_env = WaypointEnv(env_params)
    plant = training_plant(config, env_params)
    if config.rta == "off":
        return WaypointEnv(env_params, plant=plant), eval_env
    return _safe_env(config, env_params, plant), _safe_env(config, env_params, eval_env.plant)
