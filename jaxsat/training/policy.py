"""A loaded policy and the controller constants it was trained with.

``ControllerConstants``: what a policy's actions and observations mean (f_c, mass, dt,
obs_position_scale). ``LoadedPolicy``: the callable ``load_policy`` returns, carrying them.
``check_policy_constants``: a runner's refusal of a policy trained with other constants.
Plain Python: no jax, no brax.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from jaxsat.constants import DEPUTY_MASS, DT, F_C, OBS_POSITION_SCALE

__all__ = ["ControllerConstants", "LoadedPolicy", "check_policy_constants", "controller_of"]


@dataclasses.dataclass(frozen=True)
class ControllerConstants:
    """What a policy's actions and observations mean: thrust = f_c * action (N), deputy
    mass (kg), control period dt (s), observation position = offset / obs_position_scale (m).

    Defaults: today's training defaults (``jaxsat.constants``), also assumed for policies
    exported before policy.json recorded them and lacking its ``env`` block.
    """

    f_c: float = F_C
    mass: float = DEPUTY_MASS
    dt: float = DT
    obs_position_scale: float = OBS_POSITION_SCALE

    @classmethod
    def of(cls, source) -> ControllerConstants:
        """From a ControllerConstants (itself), or anything with those fields as attributes
        (a WaypointParams) or keys (a dict; missing keys take the defaults)."""
        if isinstance(source, cls):
            return source
        names = [f.name for f in dataclasses.fields(cls)]
        if isinstance(source, dict):
            return cls(**{k: float(source[k]) for k in names if k in source})
        return cls(**{k: float(getattr(source, k)) for k in names})

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def controller_of(meta: dict) -> ControllerConstants:
    """policy.json / run.json -> constants: its ``controller`` block, else its ``env`` block
    (the WaypointParams trained on, recorded by every export), else the defaults."""
    for key in ("controller", "env"):
        if isinstance(meta.get(key), dict):
            return ControllerConstants.of(meta[key])
    return ControllerConstants()


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """A deterministic policy obs (..., 6) -> action (..., 3) in [-1, 1] with the controller
    constants it was trained with. Hashable (by the network function and the constants), so
    it can be a static jit argument; network_config and meta take no part in it."""

    fn: Callable
    controller: ControllerConstants = ControllerConstants()
    network_config: dict = dataclasses.field(default_factory=dict, compare=False)
    meta: dict = dataclasses.field(default_factory=dict, compare=False)  # policy.json

    def __call__(self, obs):
        return self.fn(obs)


def check_policy_constants(
    policy, *, f_c: float, mass: float, dt: float, obs_position_scale: float
) -> None:
    """Raise ValueError if ``policy`` was trained with other controller constants than these.

    policy: a LoadedPolicy (or anything with ``.controller``); a plain callable carries no
    constants and passes. Relative tolerance 1e-9.
    """
    trained = getattr(policy, "controller", None)
    if trained is None:
        return
    runner = {"f_c": f_c, "mass": mass, "dt": dt, "obs_position_scale": obs_position_scale}
    for name, value in runner.items():
        mine = getattr(trained, name)
        if not math.isclose(mine, float(value), rel_tol=1e-9):
            raise ValueError(
                f"policy constant {name}: the policy was trained with {name} = {mine!r}, the "
                f"runner uses {name} = {float(value)!r} (run it at {mine!r} or retrain)"
            )
