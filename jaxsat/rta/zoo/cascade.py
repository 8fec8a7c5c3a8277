"""Cascades of zoo filters, as run-time-assurance 1.18.6 ``CascadedRTA`` (rta/base.py:359-387):
the filters in order from lowest to highest priority, each filtering the previous one's output;
the cascade intervened if any of them did.

Stateless like its members (the peer's ``InspectionCascadedRTA`` ends with a latched delta-v
Simplex, which has state, and is not one of these). Names are "<i>.<name>" per member.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from jaxsat.rta.zoo.base import ZooFilterBase, ZooInfo

__all__ = ["Cascade"]


@dataclasses.dataclass(frozen=True)
class Cascade(ZooFilterBase):
    """Zoo filters applied in order (a tuple, lowest priority first) on one system."""

    filters: tuple

    def __post_init__(self):
        if not (isinstance(self.filters, tuple) and self.filters):
            raise ValueError(f"Cascade.filters must be a non-empty tuple, got {self.filters!r}")
        dims = {(f.system.dim, f.system.state_dim) for f in self.filters}
        if len(dims) != 1:
            raise ValueError(f"Cascade.filters must share one state/control size, got {dims}")

    @property
    def system(self):
        return self.filters[0].system

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"{i}.{k}" for i, f in enumerate(self.filters) for k in f.names)

    def _one(self, state, u_des, dt):
        u, infos = u_des, []
        for f in self.filters:
            u, info = f._one(state, u, dt)
            infos.append(info)
        return u, ZooInfo(
            active=jnp.any(jnp.stack([i.active for i in infos])),
            intervention=jnp.linalg.norm(u - u_des),
            binding=jnp.concatenate([i.binding for i in infos]),
            values=jnp.concatenate([i.values for i in infos]),
            violation=jnp.max(jnp.stack([i.violation for i in infos])),
        )
