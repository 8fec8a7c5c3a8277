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

Certified limits: beside the samples, each plant bounds the same extremes over the continuous
path between consecutive samples (``interval_bounds``: a Taylor expansion from each end of the
interval with the remainder bounded by the plant's own acceleration bound A and jerk bound J
over the interval; each plant derives A and J from its dynamics, docs/sim_plant.md). The
certified minimum separation is <= the sampled one and the certified peak speed >= the
sampled one, by construction; the default envelope certifies nothing (-inf / inf).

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
    (inf for one agent), min_chief (A,) min distance to the chief m, max_speed (A,) m/s, at
    the samples; the ``*_cert`` fields bound the same extremes over the continuous path
    between the samples (lower bounds of the minima, upper bounds of the peaks; see
    ``interval_bounds``), never looser than the samples' side (cert <= sampled minima)."""

    min_sep: jax.Array
    min_chief: jax.Array
    max_speed: jax.Array
    min_sep_cert: jax.Array
    min_chief_cert: jax.Array
    max_speed_cert: jax.Array


def pairwise_min(pos):
    """Min agent-agent distance over pairs (A,3) -> () (inf for a single agent)."""
    A = pos.shape[0]
    if A < 2:
        return jnp.asarray(jnp.inf, pos.dtype)
    d = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1)
    d = jnp.where(jnp.eye(A, dtype=bool), jnp.inf, d)
    return d.min()


def envelope_of(rel) -> Envelope:
    """The envelope of one set of Hill states rel (A, 6) (its certified fields: the same)."""
    sep = pairwise_min(rel[:, :3])
    chief = jnp.linalg.norm(rel[:, :3], axis=-1)
    speed = jnp.linalg.norm(rel[:, 3:], axis=-1)
    return Envelope(sep, chief, speed, sep, chief, speed)


def envelope_merge(a: Envelope, b: Envelope) -> Envelope:
    """Elementwise extremes of two envelopes."""
    return Envelope(
        min_sep=jnp.minimum(a.min_sep, b.min_sep),
        min_chief=jnp.minimum(a.min_chief, b.min_chief),
        max_speed=jnp.maximum(a.max_speed, b.max_speed),
        min_sep_cert=jnp.minimum(a.min_sep_cert, b.min_sep_cert),
        min_chief_cert=jnp.minimum(a.min_chief_cert, b.min_chief_cert),
        max_speed_cert=jnp.maximum(a.max_speed_cert, b.max_speed_cert),
    )


def certify(env: Envelope, bounds) -> Envelope:
    """env with its certified fields widened by interval bounds (sep (), chief (A,),
    speed (A,)) from ``interval_bounds``: certified minima <= both, peaks >= both."""
    sep, chief, speed = bounds
    return env.replace(
        min_sep_cert=jnp.minimum(env.min_sep_cert, sep),
        min_chief_cert=jnp.minimum(env.min_chief_cert, chief),
        max_speed_cert=jnp.maximum(env.max_speed_cert, speed),
    )


def _quadratic_min(f, d, s, T):
    """min over t in [0, T] of f + d t + s t^2 / 2 (elementwise, closed form)."""
    t = -d / jnp.where(s > 0, s, 1.0)
    inside = (s > 0) & (t > 0) & (t < T)
    vertex = jnp.where(inside, f + d * t / 2.0, jnp.inf)  # f - d^2 / (2 s)
    return jnp.minimum(jnp.minimum(f, f + d * T + s * (T * T / 2.0)), vertex)


def _norm_lower(p0, v0, a0, p1, v1, a1, h, F3):
    """Lower bound of |p(t)| on [0, h] for a C^3 path with p, p', p'' = (p0, v0, a0) at 0 and
    (p1, v1, a1) at h, where |d^3/dt^3 |p|^2| <= F3: each half of the interval expanded from
    its end to second order, f = |p|^2 >= f + f' s + f'' s^2/2 - F3 s^3/6 (Lagrange)."""
    dot = lambda x, y: jnp.sum(x * y, axis=-1)  # noqa: E731
    half = h / 2.0
    q0 = _quadratic_min(dot(p0, p0), 2.0 * dot(p0, v0), 2.0 * (dot(v0, v0) + dot(p0, a0)), half)
    q1 = _quadratic_min(dot(p1, p1), -2.0 * dot(p1, v1), 2.0 * (dot(v1, v1) + dot(p1, a1)), half)
    lb = jnp.minimum(q0, q1) - F3 * (half**3 / 6.0)
    return jnp.sqrt(jnp.maximum(lb, 0.0))


def distance_bounds(x0, a0, x1, a1, h, P, V, A, J):
    """Certified minimum distances over one interval of h s between two samples of C^3 paths.

    x0, x1 (N, 6): position, velocity at the interval's ends; a0, a1 (N, 3): the paths'
    accelerations there; P, V, A, J (N,) bound |p|, |p'|, |p''|, |p'''| over the interval.
    Each half of the interval is expanded from its nearer end (s <= h/2 from it):

        |p|^2 >= f + f' s + f'' s^2/2 - F3 s^3/6, f = |p|^2, f' = 2 p.v, f'' = 2 (|v|^2 + p.a),
                 |f'''| = |2 (3 v.a + p.j)| <= F3 = 2 (3 V A + P J)   (closed-form minimum)

    Pairs use the relative states and summed bounds (P_i + P_j, ...). -> (min_sep () (inf
    for N < 2), min_chief (N,)); a non-finite bound gives -inf.
    """
    p0, v0, p1, v1 = x0[:, :3], x0[:, 3:], x1[:, :3], x1[:, 3:]
    chief = _norm_lower(p0, v0, a0, p1, v1, a1, h, 2.0 * (3.0 * V * A + P * J))
    bad = ~(jnp.isfinite(P) & jnp.isfinite(V) & jnp.isfinite(A) & jnp.isfinite(J))
    N = x0.shape[0]
    if N < 2:
        sep = jnp.asarray(jnp.inf, x0.dtype)
    else:
        rel = lambda q: q[:, None] - q[None]  # noqa: E731
        add = lambda b: b[:, None] + b[None]  # noqa: E731
        F3 = 2.0 * (3.0 * add(V) * add(A) + add(P) * add(J))
        d = _norm_lower(rel(p0), rel(v0), rel(a0), rel(p1), rel(v1), rel(a1), h, F3)
        sep = jnp.where(bad.any(), -jnp.inf, jnp.where(jnp.eye(N, dtype=bool), jnp.inf, d).min())
    return sep, jnp.where(bad, -jnp.inf, chief)


def speed_bound(v0, a0, v1, a1, h, J):
    """Certified peak |v| over one interval of h s: v, v' = (v0, a0) at 0, (v1, a1) at h
    (N, 3), J (N,) bounds |v''| over it. Each half from its nearer end (|.| is convex):
    |v| <= max(|v_end|, |v_end +- a_end h/2|) + J (h/2)^2 / 2 -> (N,) (inf if J is not finite)."""
    n = lambda x: jnp.linalg.norm(x, axis=-1)  # noqa: E731
    half = h / 2.0
    peak = jnp.maximum(jnp.maximum(n(v0), n(v0 + a0 * half)), jnp.maximum(n(v1), n(v1 - a1 * half)))
    return jnp.where(jnp.isfinite(J), peak + J * (half * half / 2.0), jnp.inf)


def interval_bounds(x0, a0, x1, a1, h, P, V, A, J):
    """``distance_bounds`` and ``speed_bound`` of one interval (the velocity's derivative is
    the acceleration a, its jerk bound J) -> (min_sep (), min_chief (N,), max_speed (N,))."""
    sep, chief = distance_bounds(x0, a0, x1, a1, h, P, V, A, J)
    return sep, chief, speed_bound(x0[:, 3:], a0, x1[:, 3:], a1, h, J)


def uncertified(env: Envelope) -> Envelope:
    """env with no certificate: certified minima -inf, certified peaks inf."""
    return env.replace(
        min_sep_cert=jnp.full_like(env.min_sep, -jnp.inf),
        min_chief_cert=jnp.full_like(env.min_chief, -jnp.inf),
        max_speed_cert=jnp.full_like(env.max_speed, jnp.inf),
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
        docstring). Default: the two tick ends only, and no certificate (a plant knows its
        own dynamics; each concrete plant overrides it)."""
        return uncertified(
            envelope_merge(envelope_of(self.true_state(prev)), envelope_of(self.true_state(state)))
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
