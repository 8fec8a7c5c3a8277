"""CW plant: the exact zero-order-hold discretization of the training dynamics.

Certified envelope (``CWPlant.envelope``): between consecutive dt / 10 samples (h s apart) the
exact CW path under the held thrust u has p'' = K p + C v + u/m with |K p| <= 3 n^2 |p| and
|C v| <= 2 n |v|. With A the sup of |p''| over the interval, |p(t)| <= |p_k| + |v_k| h + A h^2/2
and |v(t)| <= |v_k| + A h =: V, so A <= 3 n^2 (|p_k| + |v_k| h) + 2 n |v_k| + |u|/m + c A with
c = 3 n^2 h^2 / 2 + 2 n h: A <= (...) / (1 - c) (no certificate unless c < 1); and
the jerk p^(3) = K v + C p'' gives J = 3 n^2 V + 2 n A. All are taken from each end of the
interval (the larger). The bound is of the exact ODE in exact arithmetic; a float32 plant adds
its rounding (~1e-5 m at 150 m).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.constants import DEPUTY_MASS, DT, N_DEFAULT
from jaxsat.dynamics.cw import cw_discretize, cw_drift
from jaxsat.params import config, require_x64
from jaxsat.plants.base import (
    Envelope,
    Plant,
    PlantState,
    certify,
    envelope_merge,
    envelope_of,
    interval_bounds,
)
from jaxsat.validation import check_bool, check_positive

#: samples per tick of the exact ZOH solution that ``envelope`` takes (dt / 10 apart)
ENVELOPE_SAMPLES = 10


@config(static=("n", "dt", "mass", "dtype", "increment"), derived_static=("phi", "gamma", "sub"))
class CWPlant(Plant):
    """Linear CW plant: rel_{k+1} = Phi(dt) rel_k + Gamma(dt) u_k (exact ZOH, SPEC section 3).

    Phi and Gamma are computed on the host in float64 at construction (numpy, whatever JAX's
    x64 setting: float32 training has no float64 in the graph) and applied in ``dtype``
    (float32 for training) as compile-time constants. So n, dt and mass are structure
    (static): a new value is a new program, and nothing can vary one of them as data while the
    matrices keep the old value (a ``RandomizedPlant`` refuses them; a sweep groups their
    levels into programs). Deterministic: ``step`` ignores its key.

    ``increment=True`` applies the same step as rel_k + ((Phi - I) rel_k + Gamma u_k): Phi's
    diagonal 1 + O((n dt)^2) rounds in float32, and that rounding accumulates over steps
    (~1e-3 m in 200 steps at 150 m); the increment form keeps the identity exact (~10x less).
    """

    stochastic = False

    n: float = N_DEFAULT
    dt: float = DT
    mass: float = DEPUTY_MASS
    dtype: str = "float64"
    increment: bool = False

    def __post_init__(self):
        check_positive("CWPlant", "n", self.n)
        check_positive("CWPlant", "dt", self.dt)
        check_positive("CWPlant", "mass", self.mass)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"CWPlant.dtype must be 'float32' or 'float64', got {self.dtype!r}")
        check_bool("CWPlant", "increment", self.increment)
        phi, gamma = cw_discretize(self.n, self.dt, self.mass)
        self._derive("phi", tuple(map(tuple, phi.tolist())))  # hashable: static aux data
        self._derive("gamma", tuple(map(tuple, gamma.tolist())))
        k = ENVELOPE_SAMPLES
        sub = [cw_discretize(self.n, self.dt * i / k, self.mass) for i in range(1, k)]
        rows = lambda m: tuple(map(tuple, m.tolist()))  # noqa: E731  hashable aux data
        self._derive("sub", tuple((rows(p), rows(g)) for p, g in sub))

    @property
    def matrices(self):
        """(Phi (6,6), Gamma (6,3)) in the plant dtype."""
        return (
            jnp.asarray(np.asarray(self.phi), self.dtype),
            jnp.asarray(np.asarray(self.gamma), self.dtype),
        )

    def init(self, rel0, key=None):
        if self.dtype == "float64":
            require_x64("CWPlant(dtype='float64')")
        rel0 = jnp.asarray(rel0, self.dtype)
        return PlantState(rel=rel0, t=jnp.zeros((), self.dtype))

    def step(self, state, thrust, key=None):
        Phi, Gamma = self.matrices
        thrust = jnp.asarray(thrust, self.dtype)
        if self.increment:
            delta = jnp.asarray(np.asarray(self.phi) - np.eye(6), self.dtype)  # in float64
            rel = state.rel + (state.rel @ delta.T + thrust @ Gamma.T)
        else:
            rel = state.rel @ Phi.T + thrust @ Gamma.T
        return PlantState(rel=rel, t=state.t + jnp.asarray(self.dt, self.dtype))

    def envelope(self, prev, thrust, state) -> Envelope:
        """Extremes over the exact ZOH solution sampled every dt / 10 (ends included); the
        certified fields bound the continuous path between the samples (module docstring)."""
        phis = jnp.asarray(np.asarray([p for p, _ in self.sub]), self.dtype)  # (k-1, 6, 6)
        gams = jnp.asarray(np.asarray([g for _, g in self.sub]), self.dtype)  # (k-1, 6, 3)
        thrust = jnp.asarray(thrust, self.dtype)
        mids = jnp.einsum("kij,aj->kai", phis, prev.rel) + jnp.einsum("kij,aj->kai", gams, thrust)
        env = envelope_merge(envelope_of(prev.rel), envelope_of(state.rel))
        for i in range(mids.shape[0]):
            env = envelope_merge(env, envelope_of(mids[i]))
        xs = jnp.concatenate([prev.rel[None], mids, state.rel[None]])  # (k+1, A, 6)
        return certify(env, self._interval_bounds(xs, thrust))

    def _interval_bounds(self, xs, thrust):
        """Certified extremes over the k intervals between the samples xs (k+1, A, 6) under
        thrust (A, 3) N -> (min_sep (), min_chief (A,), max_speed (A,))."""
        n, h = self.n, self.dt / ENVELOPE_SAMPLES
        acc = cw_drift(xs, n) + thrust / self.mass  # (k+1, A, 3): exact p'' at the samples
        p = jnp.linalg.norm(xs[..., :3], axis=-1)
        v = jnp.linalg.norm(xs[..., 3:], axis=-1)
        u = jnp.linalg.norm(thrust, axis=-1) / self.mass
        c = 3.0 * n * n * h * h / 2.0 + 2.0 * n * h
        A = (3.0 * n * n * (p + v * h) + 2.0 * n * v + u) / (1.0 - c) if c < 1.0 else p * jnp.inf
        P, V = p + v * h + A * (h * h / 2.0), v + A * h
        J = 3.0 * n * n * V + 2.0 * n * A
        P, V, A, J = (jnp.maximum(b[:-1], b[1:]) for b in (P, V, A, J))
        sep, chief, speed = jax.vmap(interval_bounds, in_axes=(0, 0, 0, 0, None, 0, 0, 0, 0))(
            xs[:-1], acc[:-1], xs[1:], acc[1:], h, P, V, A, J
        )
        return sep.min(), chief.min(axis=0), speed.max(axis=0)

    def true_state(self, state) -> jax.Array:
        return state.rel

    def with_true_state(self, state, rel):
        return state.replace(rel=jnp.asarray(rel, self.dtype))
