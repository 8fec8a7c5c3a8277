"""Importing this module registers jaxsat's gymnasium ids (``jaxsat.gym.register_envs``).

    env = gymnasium.make("jaxsat.gym_ids:jaxsat/Docking-v0")    # a fresh process, no import

gymnasium >= 1.0 finds a third-party id only in a module the id names ("module:id") or one
the process imported; this module exists to be named there, and registering is its only
effect (every other jaxsat module imports without side effects).
"""

from jaxsat.gym import register_envs

__all__ = ["IDS"]

#: the registered ids
IDS = register_envs()
