"""The zoo's constraint protocol: h(state) >= 0 safe, a pure function batched over (..., d).

A ``Constraint`` is a hashable description (static under jit): a module-level function
``fn(state (..., d), **params) -> (...)`` (d = 4 for 2D, 6 for 3D Hill states, position first),
its parameters, a bias added to the value, and the polynomial class-kappa strengtheners the ASIF
kinds use. Its value, gradient and strengthening are pure functions of the state, batched over
any leading axes (agents, runs, steps).

Everything follows run-time-assurance 1.18.6 (files under ``run_time_assurance/``):

- ``ConstraintModule.compute`` returns ``_compute(state) + bias`` (constraint.py:149); the
  gradient is ``jax.grad(_compute)``, without the bias (constraint.py:109);
- ``alpha_negative`` defaults to ``10 * alpha(x)`` (constraint.py:222-224) and ``bias_negative``
  to -0.01 (constraint.py:85), used by the explicit ASIF when h < 0 (rta/asif.py:406-413);
- ``PolynomialConstraintStrengthener(coefs)(x) = sum_i coefs[i] x^i`` (constraint.py:389-392);
- ``ConstraintMagnitudeStateLimit``: limit^2 - state[i]^2, alpha [0, 0.0005, 0, 0.001]
  (constraint.py:272-297);
- ``norm_with_delta(x, delta) = sqrt(sum x^2 + delta)`` (utils/utils.py:11-28);
- docking relative speed v0 + v1 (|r|_delta - d0) - |v|_delta, delta 1e-5: 3D
  ``ConstraintCWH3dRelativeVelocity`` (zoo/cwh/docking_3d.py:637-680, alpha
  [0, 0.05, 0, 0.005], line 668) and 2D ``ConstraintDocking2dRelativeVelocity``
  (zoo/cwh/docking_2d.py:576-620, alpha [0, 0.01, 0, 0.1], line 607); the docking sets give it
  bias -1e-4 (docking_3d.py:150-154, docking_2d.py:127-131).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = [
    "Constraint",
    "axis_speed",
    "docking_constraints",
    "norm_with_delta",
    "polynomial",
    "relative_speed",
]


def norm_with_delta(x, delta):
    """sqrt(|x|^2 + delta) over the last axis -> (...): the peer's differentiable norm."""
    return jnp.sqrt(jnp.sum(jnp.square(x), axis=-1) + delta)


def polynomial(coefs: tuple[float, ...], x):
    """sum_i coefs[i] x^i (the peer's PolynomialConstraintStrengthener) -> like x."""
    out = jnp.zeros_like(x)
    for i, c in enumerate(coefs):
        out = out + c * x**i
    return out


def relative_speed(state, *, v0, v1, v0_distance, delta, dim):
    """Docking speed limit v0 + v1 (|r| - d0) - |v| (norms with delta) -> (...) m/s.

    state (..., >= 2 dim): position (..., :dim) m, velocity (..., dim:2 dim) m/s; v0 m/s,
    v1 1/s, d0 m."""
    return (
        v0
        + v1 * (norm_with_delta(state[..., :dim], delta) - v0_distance)
        - norm_with_delta(state[..., dim : 2 * dim], delta)
    )


def axis_speed(state, *, limit, index):
    """limit^2 - state[index]^2 -> (...) (m/s)^2: the per-axis speed magnitude limit."""
    return limit**2 - state[..., index] ** 2


@dataclasses.dataclass(frozen=True)
class Constraint:
    """One safety constraint h(state) = fn(state, **params) + bias >= 0 (hashable, static).

    alpha: coefficients of the class-kappa polynomial; alpha_negative: the one used where
    h < 0 (None: 10 alpha); bias_negative: added to it there (the peer's defaults)."""

    name: str
    fn: Callable
    params: tuple[tuple[str, float], ...]
    alpha: tuple[float, ...]
    alpha_negative: tuple[float, ...] | None = None
    bias: float = 0.0
    bias_negative: float = -0.01

    def raw(self, state):
        """fn(state) without the bias -> (...)."""
        return self.fn(state, **dict(self.params))

    def value(self, state):
        """h(state) = fn(state) + bias -> (...); >= 0 is safe."""
        return self.raw(state) + self.bias

    def grad(self, state):
        """dh/dstate -> (..., d), batched (jax.grad of the unbatched function)."""
        g = jax.grad(lambda s: self.raw(s))
        return jnp.vectorize(g, signature="(d)->(d)")(state)

    def strengthen(self, x):
        """alpha(x) -> like x."""
        return polynomial(self.alpha, x)

    def strengthen_negative(self, x):
        """alpha_negative(x) (default 10 alpha(x)), without bias_negative -> like x."""
        if self.alpha_negative is None:
            return 10.0 * polynomial(self.alpha, x)
        return polynomial(self.alpha_negative, x)


def docking_constraints(
    dim: int,
    *,
    n: float,
    v0: float = 0.2,
    v1_coef: float | None = None,
    v0_distance: float = 0.0,
    x_vel_limit: float = 10.0,
    y_vel_limit: float = 10.0,
    z_vel_limit: float = 10.0,
) -> tuple[Constraint, ...]:
    """The peer's docking set ("rel_vel", "x_vel", "y_vel"[, "z_vel"]) for dim 2 or 3.

    Defaults: v0 0.2 m/s, limits 10 m/s (docking_2d.py:30-35), v1 = v1_coef n with v1_coef 4
    in 3D (docking_3d.py:33-36, 117) and 2 in 2D (docking_2d.py:33, 96)."""
    if dim not in (2, 3):
        raise ValueError(f"docking_constraints: dim must be 2 or 3, got {dim!r}")
    if v1_coef is None:
        v1_coef = 4.0 if dim == 3 else 2.0
    rel = Constraint(
        "rel_vel",
        relative_speed,
        (
            ("v0", float(v0)),
            ("v1", float(v1_coef) * float(n)),
            ("v0_distance", float(v0_distance)),
            ("delta", 1e-5),
            ("dim", dim),
        ),
        alpha=(0.0, 0.05, 0.0, 0.005) if dim == 3 else (0.0, 0.01, 0.0, 0.1),
        bias=-1e-4,
    )
    limits = (x_vel_limit, y_vel_limit, z_vel_limit)[:dim]
    axes = tuple(
        Constraint(
            f"{'xyz'[i]}_vel",
            axis_speed,
            (("limit", float(lim)), ("index", dim + i)),
            alpha=(0.0, 0.0005, 0.0, 0.001),
        )
        for i, lim in enumerate(limits)
    )
    return (rel, *axes)
