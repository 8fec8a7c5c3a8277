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
    plant.envelope(prev, thrust, state) -> Envelope   extremes of the true state over the last
                                                   tick's integrator substeps (metrics)

Plants are ``jaxsat.params.config`` classes: frozen dataclasses validated at construction and
pytrees whose numeric parameters are leaves (pass a plant to a jitted function as an ordinary
argument: new values do not recompile; vmap it for per-run parameters) and whose structure
(modes, loop counts) is static. State is a pytree; batching over environments is ``jax.vmap``
outside. A plant never imports another plant. ``plant.n`` (rad/s) is the chief mean motion
used by the CW drift model of the RTA filter; ``plant.dt`` is the nominal control period (s,
static); ``plant.mass`` the deputy mass (kg).

Between ticks: ``envelope`` reports the minimum agent-agent and agent-chief distances and the
peak speeds over every integrator substep of the tick from ``prev`` to ``state`` (the tick's
ends included). The default uses the tick ends only; a plant that integrates in substeps
overrides it (CW: the exact ZOH solution sampled at ``dt / 10``; J2: every RK4 substep; CPS:
every lab substep of the emulated quadrotors), so metrics see between ticks.

Randomness: ``plant.stochastic`` is True unless a plant declares itself deterministic (its
step and init ignore their key). The closed loop (``jaxsat.loop``) hands a stochastic plant a
fresh key every step, so a plant that draws random numbers cannot be given a stale one.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class PlantState:
    """Minimal plant state: Hill relative states (A, 6) and elapsed time (s)."""

    rel: jax.Array
    t: jax.Array


@struct.dataclass
class Envelope:
    """Extremes of the true Hill states over one tick: min_sep () min agent-agent distance m
    (inf for one agent), min_chief (A,) min distance to the chief m, max_speed (A,) m/s."""

    min_sep: jax.Array
    min_chief: jax.Array
    max_speed: jax.Array


def pairwise_min(pos):
    """Min agent-agent distance over pairs (A,3) -> () (inf for a single agent)."""
    A = pos.shape[0]
    if A < 2:
        return jnp.asarray(jnp.inf, pos.dtype)
    d = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1)
    d = jnp.where(jnp.eye(A, dtype=bool), jnp.inf, d)
    return d.min()


def envelope_of(rel) -> Envelope:
    """The envelope of one set of Hill states rel (A, 6)."""
    return Envelope(
        min_sep=pairwise_min(rel[:, :3]),
        min_chief=jnp.linalg.norm(rel[:, :3], axis=-1),
        max_speed=jnp.linalg.norm(rel[:, 3:], axis=-1),
    )


def envelope_merge(a: Envelope, b: Envelope) -> Envelope:
    """Elementwise extremes of two envelopes."""
    return Envelope(
        min_sep=jnp.minimum(a.min_sep, b.min_sep),
        min_chief=jnp.minimum(a.min_chief, b.min_chief),
        max_speed=jnp.maximum(a.max_speed, b.max_speed),
    )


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

    def envelope(self, prev: Any, thrust: jax.Array, state: Any) -> Envelope:
        """Extremes over the tick prev -> state under thrust (A, 3) N (see the module
        docstring). Default: the two tick ends only; substepping plants override it."""
        return envelope_merge(
            envelope_of(self.true_state(prev)), envelope_of(self.true_state(state))
        )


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

    def envelope(self, prev, thrust, state) -> Envelope:
        return self.inner.envelope(prev.inner, thrust, state.inner)
