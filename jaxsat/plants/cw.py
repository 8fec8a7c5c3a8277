"""CW plant: the exact zero-order-hold discretization of the training dynamics."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxsat.dynamics.cw import cw_discretize, mean_motion
from jaxsat.plants.base import Plant, PlantState
from jaxsat.validation import check_positive

R_EARTH = 6378136.3  # m, EGM96
N_DEFAULT = mean_motion(R_EARTH + 500e3)  # 500 km circular chief orbit, ~1.1068e-3 rad/s


@dataclasses.dataclass(frozen=True)
class CWPlant(Plant):
    """Linear CW plant: rel_{k+1} = Phi(dt) rel_k + Gamma(dt) u_k (exact ZOH, SPEC section 3).

    Phi and Gamma are computed once in float64 and applied in ``dtype`` (float32 for training).
    """

    n: float = N_DEFAULT
    dt: float = 1.0
    mass: float = 1.0
    dtype: str = "float64"

    def __post_init__(self):
        check_positive("CWPlant", "n", self.n)
        check_positive("CWPlant", "dt", self.dt)
        check_positive("CWPlant", "mass", self.mass)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"CWPlant.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def matrices(self):
        """(Phi (6,6), Gamma (6,3)) in the plant dtype."""
        Phi, Gamma = cw_discretize(self.n, self.dt, self.mass)
        return jnp.asarray(Phi, self.dtype), jnp.asarray(Gamma, self.dtype)

    def init(self, rel0, key=None):
        rel0 = jnp.asarray(rel0, self.dtype)
        return PlantState(rel=rel0, t=jnp.zeros((), self.dtype))

    def step(self, state, thrust, key=None):
        Phi, Gamma = self.matrices
        thrust = jnp.asarray(thrust, self.dtype)
        rel = state.rel @ Phi.T + thrust @ Gamma.T
        return PlantState(rel=rel, t=state.t + jnp.asarray(self.dt, self.dtype))

    def true_state(self, state) -> jax.Array:
        return state.rel

    def with_true_state(self, state, rel):
        return state.replace(rel=jnp.asarray(rel, self.dtype))
