"""Any zoo filter as the closed loop's RTA: ``ClosedLoop(rta=ZooRTA(zoo.make(...)))``.

The closed loop calls ``rta(meas (A, 6), acc (A, 3), nominal (A, 3) N, n) -> (thrust, info)``
with info.active / intervention / fault / residual (A,) (docs/architecture.md, "Add a filter").
The zoo filter filters every deputy's measured state on its own model (its CWHSystem's mass and
mean motion: build it with the plant's, ``make(name, m=plant.mass, n=plant.n)``); the loop's
``n`` and measured accelerations are not used. An agent whose measured state or nominal thrust
is not finite gets zero thrust and fault = 1. residual is the filter's ``violation`` (ASIF:
the hard-row violation at the QP solution; Simplex: 0); ``binding`` (A, C) is passed through.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.params import config
from jaxsat.rta.zoo.registry import make, parameters

__all__ = ["ZooRTA", "ZooRTAInfo", "zoo_rta"]


@struct.dataclass
class ZooRTAInfo:
    """Per-deputy (A,) active, intervention N, fault, residual; binding (A, C) bool."""

    active: jax.Array
    intervention: jax.Array
    fault: jax.Array
    residual: jax.Array
    binding: jax.Array


@config(static=("filt", "step_size"))
class ZooRTA:
    """A zoo filter (3D) at control period step_size s, in the closed loop's RTA protocol."""

    filt: object
    step_size: float = 1.0

    def __post_init__(self):
        system = getattr(self.filt, "system", None)
        if system is None or system.dim != 3:
            raise ValueError(f"ZooRTA.filt must be a 3D zoo filter, got {self.filt!r}")
        dt = self.step_size
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
            raise ValueError(f"ZooRTA.step_size must be a number of seconds > 0, got {dt!r}")

    def __call__(self, meas, acc, nominal, n):
        meas = jnp.asarray(meas, jnp.float64)
        nominal = jnp.asarray(nominal, jnp.float64)
        ok = jnp.all(jnp.isfinite(meas), -1) & jnp.all(jnp.isfinite(nominal), -1)
        u, info = self.filt(
            jnp.where(ok[:, None], meas, 0.0),
            jnp.where(ok[:, None], nominal, 0.0),
            float(self.step_size),
        )
        ok = ok & jnp.all(jnp.isfinite(u), -1)
        thrust = jnp.where(ok[:, None], u, 0.0)
        return thrust, ZooRTAInfo(
            active=info.active | ~ok,
            intervention=jnp.where(ok, jnp.linalg.norm(thrust - nominal, axis=-1), 0.0),
            fault=~ok,
            residual=jnp.where(ok, info.violation, 0.0),
            binding=info.binding,
        )


def zoo_rta(name: str, *, mass: float, n: float, dt: float, agents: int) -> ZooRTA:
    """The zoo filter ``name`` as a closed loop's RTA on a plant of deputy mass kg, mean
    motion n rad/s and control period dt s with ``agents`` deputies (a multi-deputy filter
    gets that count). ValueError (one line) for a filter the closed loop cannot take: a
    stateful one (latched, delta-v budget: their state lives in a task's episode,
    ``jaxsat.envs.episodes``) or one of other states than (A, 6)."""
    allowed = parameters(name)
    kw = {"m": float(mass), "n": float(n), "num_deputies": int(agents)}
    if "num_deputies" in allowed and agents < 2:
        raise ValueError(f"--rta {name}: a multi-deputy filter needs at least 2 agents")
    filt = make(name, **{k: v for k, v in kw.items() if k in allowed})
    if hasattr(filt, "init"):
        raise ValueError(
            f"--rta {name}: a stateful filter (it latches) runs in task episodes "
            "(evaluate.py task), not in the waypoint closed loop"
        )
    system = filt.system
    if system.dim != 3 or system.state_dim != 6:
        raise ValueError(
            f"--rta {name}: filters states of size {system.state_dim} in {system.dim}D; the "
            "closed loop gives 3D Hill states (A, 6)"
        )
    return ZooRTA(filt, step_size=float(dt))
