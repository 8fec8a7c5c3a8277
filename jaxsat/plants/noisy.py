"""Noisy plant: Gaussian process and measurement noise around any other plant (training-time
disturbances, "domain randomisation").

Each control period draws, per deputy and axis,

    a ~ N(0, accel_std^2)           m/s^2, held over the period: thrust_in = thrust + mass * a
    e ~ N(0, diag(pos_std^2, vel_std^2))   m and m/s, added to the measurement until the next step

``true_state`` is the inner plant's (rewards, metrics and termination stay on the truth);
``observe`` returns the inner plant's measurement plus e. The commanded thrust, not the
disturbed one, is what the env counts as delta-v. With every std at 0 the plant reproduces the
inner one exactly (the draws are still made).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.params import config
from jaxsat.plants.base import Plant, WrappedPlant
from jaxsat.plants.cw import CWPlant
from jaxsat.validation import check_positive


@struct.dataclass
class NoisyState:
    """Inner plant state, the current measurement error (A, 6) and the last step's process
    acceleration (A, 3) m/s^2 (the envelope's thrust is the disturbed one)."""

    inner: Any
    error: jax.Array
    accel: jax.Array


@config
class NoisyPlant(WrappedPlant):
    """Process noise (acceleration) and measurement noise (position, velocity) around ``inner``.

    Data: the three standard deviations (and the inner plant's data)."""

    inner: Plant = CWPlant()
    accel_std: float = 0.0  # m/s^2 per axis, held over each control period
    pos_std: float = 0.0  # m per axis, measurement noise
    vel_std: float = 0.0  # m/s per axis, measurement noise

    def __post_init__(self):
        o = "NoisyPlant"
        if not isinstance(self.inner, Plant):
            raise ValueError(f"{o}.inner must be a Plant, got {type(self.inner).__name__}")
        for f in ("accel_std", "pos_std", "vel_std"):
            check_positive(o, f, getattr(self, f), allow_zero=True)

    def _error(self, key, like):
        std = jnp.repeat(jnp.stack([self.pos_std, self.vel_std]), 3).astype(like.dtype)
        return std * jax.random.normal(key, like.shape, like.dtype)

    def init(self, rel0, key):
        k_inner, k_obs = jax.random.split(key)
        inner = self.inner.init(rel0, k_inner)
        obs = self.inner.observe(inner)
        accel = jnp.zeros(obs.shape[:-1] + (3,), obs.dtype)
        return NoisyState(inner=inner, error=self._error(k_obs, obs), accel=accel)

    def step(self, state, thrust, key):
        k_inner, k_acc, k_obs = jax.random.split(key, 3)
        thrust = jnp.asarray(thrust)
        accel = self.accel_std * jax.random.normal(k_acc, thrust.shape, thrust.dtype)
        inner = self.inner.step(state.inner, thrust + self.mass * accel, k_inner)
        error = self._error(k_obs, self.inner.observe(inner))
        return NoisyState(inner=inner, error=error, accel=accel)

    def envelope(self, prev, thrust, state):
        """The inner plant's envelope under the thrust it was stepped with (disturbed)."""
        thrust = jnp.asarray(thrust) + self.mass * state.accel
        return self.inner.envelope(prev.inner, thrust, state.inner)

    def observe(self, state) -> jax.Array:
        return self.inner.observe(state.inner) + state.error
