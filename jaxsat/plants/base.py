"""The plant interface every dynamics backend implements.

A plant advances the Hill-frame relative states of ``n_agents`` deputies about the chief
(agent 0, unactuated, at the Hill origin). All arrays are per deputy, leading axis A:

    state = plant.init(rel0 (A, 6), key)            Hill relative states, m and m/s
    state = plant.step(state, thrust (A, 3), key)   one control period, Hill-frame thrust (N)
                                                   held (zero-order hold) across the period
    plant.observe(state)  -> (A, 6)  what the controller measures (may be noisy/delayed)
    plant.true_state(state) -> (A, 6)  ground-truth Hill relative state (for metrics)
    plant.elapsed(state) -> ()      simulated time, s
    plant.with_true_state(state, rel (A, 6)) -> state   overwrite the deputies' states

Plants are ``jaxsat.params.config`` classes: frozen dataclasses validated at construction and
pytrees whose numeric parameters are leaves (pass a plant to a jitted function as an ordinary
argument: new values do not recompile; vmap it for per-run parameters) and whose structure
(modes, loop counts) is static. State is a pytree; batching over environments is ``jax.vmap``
outside. A plant never imports another plant. ``plant.n`` (rad/s) is the chief mean motion
used by the CW drift model of the RTA filter; ``plant.dt`` is the nominal control period (s,
static); ``plant.mass`` the deputy mass (kg).

Randomness: ``plant.stochastic`` is True unless a plant declares itself deterministic (its
step and init ignore their key). The closed loop (``jaxsat.loop``) hands a stochastic plant a
fresh key every step, so a plant that draws random numbers cannot be given a stale one.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class PlantState:
    """Minimal plant state: Hill relative states (A, 6) and elapsed time (s)."""

    rel: jax.Array
    t: jax.Array


class Plant(abc.ABC):
    """Abstract plant; see the module docstring for the contract."""

    n: float
    dt: float
    mass: float
    #: False only for plants whose step/init never use their key (they skip key splitting in
    #: the hot loop); every other plant gets a fresh key per step from the closed loop.
    stochastic = True

    @abc.abstractmethod
    def init(self, rel0: jax.Array, key: jax.Array) -> Any:
        """Plant state from Hill relative states rel0 (A, 6)."""

    @abc.abstractmethod
    def step(self, state: Any, thrust: jax.Array, key: jax.Array) -> Any:
        """Advance one control period under Hill-frame thrust (A, 3) N."""

    def observe(self, state: Any) -> jax.Array:
        """Controller's measurement of the Hill relative states -> (A, 6)."""
        return self.true_state(state)

    @abc.abstractmethod
    def true_state(self, state: Any) -> jax.Array:
        """Ground-truth Hill relative states -> (A, 6), m and m/s."""

    def with_true_state(self, state: Any, rel: jax.Array) -> Any:
        """State with the deputies' Hill relative states replaced by rel (A, 6).

        Used by hardware-in-the-loop state feedback (the measured lab state replaces the
        simulated one). Plants that support it override this.
        """
        raise NotImplementedError(f"{type(self).__name__} does not support state replacement")

    def elapsed(self, state: Any) -> jax.Array:
        """Simulated time since init -> (), s."""
        return state.t


class WrappedPlant(Plant):
    """A plant around another one (``self.inner``) whose state pytree has an ``inner`` field.

    The constants (n, dt, mass), the true state, its replacement and the elapsed time are the
    inner plant's; subclasses add what they change (e.g. the lab, noise).
    """

    inner: Plant

    @property
    def n(self) -> float:
        return self.inner.n

    @property
    def dt(self) -> float:
        return self.inner.dt

    @property
    def mass(self) -> float:
        return self.inner.mass

    def true_state(self, state) -> jax.Array:
        return self.inner.true_state(state.inner)

    def with_true_state(self, state, rel):
        return state.replace(inner=self.inner.with_true_state(state.inner, rel))

    def elapsed(self, state) -> jax.Array:
        return self.inner.elapsed(state.inner)
