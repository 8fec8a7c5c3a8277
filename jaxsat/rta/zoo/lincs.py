"""The paper's filter (jaxsat.rta.RTAFilter, its presets) in the zoo protocol.

``filt(state (..., A, 6), u_des (..., A, 3), step_size)``: unlike the single-agent kinds, the
agents (axis -2) are filtered jointly (each deputy keeps off the others and the chief), so the
agent axis is part of the problem; the axes before it are batched. The protocol has no measured
acceleration: the acceleration row (docs/rta.md "Rows") is linearised at the acceleration
the clipped desired thrust would give, f(x) + clip(u_des, -f_c, f_c)/m, and the filter's dt is
step_size. The robust preset predicts the held thrust; here it holds none (zero).

Attribution per agent over names ("collision", "speed", "acceleration", "discrete_speed",
"u_box"): the row's slack is in use at the QP solution (RTAInfo.slack < 0; collision: any
deputy or the chief). values (..., A, 2): the collision barrier min_j (|d_j|^2 - r_c^2)/2 over
the other agents and the chief, and the speed barrier (v_c^2 - |v|^2)/2 (barriers.py:6-9).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxsat.dynamics.cw import cw_drift
from jaxsat.params import require_x64
from jaxsat.rta.barriers import RTAParams
from jaxsat.rta.filter import RTAFilter
from jaxsat.rta.zoo.backup import CWHSystem
from jaxsat.rta.zoo.base import ZooInfo, check_step_size

__all__ = ["LincsFilter"]


@dataclasses.dataclass(frozen=True)
class LincsFilter:
    """The paper's RTA filter ``params`` at mean motion ``n`` rad/s (zoo protocol, agents
    on axis -2)."""

    params: RTAParams
    n: float

    @property
    def system(self) -> CWHSystem:
        return CWHSystem(3, self.params.mass, self.n)

    @property
    def names(self) -> tuple[str, ...]:
        return ("collision", "speed", "acceleration", "discrete_speed", "u_box")

    def _one(self, rel, u_des, dt):
        p = dataclasses.replace(self.params, dt=dt)
        acc = cw_drift(rel, self.n) + jnp.clip(u_des, -p.f_c, p.f_c) / p.mass
        u, info = RTAFilter(p)(rel, acc, u_des, self.n)
        A = rel.shape[0]
        s = info.slack  # (A, A + 1 + 3 + 3)
        binding = jnp.stack(
            [
                jnp.any(s[:, : A + 1] < 0, axis=1),
                s[:, A + 1] < 0,
                s[:, A + 2] < 0,
                s[:, A + 3] < 0,
                jnp.any(s[:, A + 4 :] < 0, axis=1),
            ],
            axis=1,
        )
        others = jnp.concatenate([rel[:, :3], jnp.zeros((1, 3), rel.dtype)])
        d2 = jnp.sum((rel[:, None, :3] - others[None]) ** 2, -1)
        d2 = jnp.where(jnp.arange(A + 1)[None, :] == jnp.arange(A)[:, None], jnp.inf, d2)
        values = jnp.stack(
            [
                0.5 * (jnp.min(d2, axis=1) - p.r_c**2),
                0.5 * (p.v_c**2 - jnp.sum(rel[:, 3:] ** 2, -1)),
            ],
            axis=1,
        )
        return u, ZooInfo(
            active=info.active,
            intervention=info.intervention,
            binding=binding,
            values=values,
            violation=-jnp.min(s, axis=1),
        )

    def __call__(self, state, u_des, step_size):
        require_x64("LincsFilter")
        dt = check_step_size(step_size)
        state = jnp.asarray(state, jnp.float64)
        u_des = jnp.asarray(u_des, jnp.float64)
        if state.ndim < 2 or state.shape[-1] != 6 or u_des.shape != state.shape[:-1] + (3,):
            raise ValueError(
                "LincsFilter: state must be (..., A, 6) and u_des (..., A, 3), got "
                f"{state.shape} and {u_des.shape}"
            )
        lead, A = state.shape[:-2], state.shape[-2]
        out, info = jax.vmap(self._one, in_axes=(0, 0, None))(
            state.reshape(-1, A, 6), u_des.reshape(-1, A, 3), dt
        )
        return out.reshape(*lead, A, 3), jax.tree.map(
            lambda a: a.reshape(*lead, *a.shape[1:]), info
        )
