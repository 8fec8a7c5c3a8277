"""The 1v1 inspection constraint set and its plant model, as run-time-assurance 1.18.6
``Inspection1v1RTA`` (zoo/cwh/inspection_1v1.py; line numbers below are that file's).

State (..., 8): Hill position m, velocity m/s, Sun angle rad (the Sun vector is
-[cos a, sin a, 0], line 366-368), delta-v used m/s. Model f(x) = [A x, sun_vel, 0],
g = [B; 0; 0] (lines 347-352); sun_vel = -n (line 43). Defaults (lines 31-43): chief and
deputy radii 5 m, v0 0.2 m/s, v1_coef 2, r_max 1000 m, fov 60 deg, velocity limit 1 m/s,
u_max 1 N; a_max = u_max/m - 3 n^2 r_max - 2 n vmax with vmax = min(vel_limit, v0 + v1 r_max)
(lines 211-215). Constraints in the peer's order (lines 235-317, use_hocbf False):

- rel_vel: the docking speed limit, bias -1e-3 (lines 238-243; docking_3d.py:637-680);
- sun: conic keep-out zone rotating with the Sun, braking form sqrt(2 a_max d) + dp.dv / d
  (d the signed distance to the cone, dp/dv position/velocity relative to the cone's nearest
  point), alpha [0, 0.001, 0, 0.0001], bias -1e-3 (lines 244-255, 813-905);
- r_max: keep-in sphere sqrt(2 a_max (r_max - |p|)) - p.v/|p|, alpha [0, 0.01, 0, 0.001],
  bias -1e-3 (lines 256-261, 988-1043);
- PSM: the passively safe maneuver, min over t = 1..100 s of the closed-form CW free drift's
  distance to the chief minus 10 m, alpha [0, 0.01, 0, 0.001] (lines 262-271, 908-975);
- x/y/z_vel: limit^2 - v_i^2 with limit 1 m/s, alpha [0, 0.1, 0, 0.01], bias -1e-3
  (lines 272-298);
- chief_collision: sqrt(2 a_max (|p| - R)) + p.v/|p| with R 10 m, alpha
  [0, 0.01, 0, 0.001] (lines 311-315, 747-810).

The peer's branches (lax.cond on the sign of the distance, lines 779-785, 880-888, 1012-1018)
are jnp.where with both sides guarded, so values and gradients are the taken branch's.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.rta.zoo.backup import CWHSystem
from jaxsat.rta.zoo.constraints import Constraint, axis_speed, relative_speed

__all__ = [
    "InspectionSystem",
    "braking_keep_in",
    "braking_keep_out",
    "inspection_constraints",
    "passively_safe",
    "sun_cone",
]


@dataclasses.dataclass(frozen=True)
class InspectionSystem:
    """CW dynamics with the Sun angle and the used delta-v appended: state (..., 8),
    control (..., 3) N; sun_vel rad/s (None: -n)."""

    cw: CWHSystem = CWHSystem()
    sun_vel: float | None = None

    @property
    def dim(self) -> int:
        return 3

    @property
    def state_dim(self) -> int:
        return 8

    def f(self, state):
        """[A x, sun_vel, 0] -> (..., 8)."""
        sv = -self.cw.n if self.sun_vel is None else self.sun_vel
        xd = self.cw.f(state[..., :6])
        tail = jnp.broadcast_to(jnp.asarray([sv, 0.0], state.dtype), (*state.shape[:-1], 2))
        return jnp.concatenate([xd, tail], axis=-1)

    def g(self):
        """[B; 0; 0] (8, 3)."""
        return jnp.concatenate([self.cw.g(), jnp.zeros((2, 3))])


def _signed_sqrt(two_a, d):
    """sqrt(two_a d) for d >= 0, -sqrt(-two_a d) below, with finite gradients on both sides."""
    pos = d >= 0
    return jnp.where(
        pos,
        jnp.sqrt(two_a * jnp.where(pos, d, 1.0)),
        -jnp.sqrt(two_a * jnp.where(pos, 1.0, -d)),
    )


def braking_keep_out(state, *, radius, a_max):
    """Chief collision: +-sqrt(2 a_max |(|p| - R)|) + p.v/|p| -> (...) m/s."""
    p, v = state[..., :3], state[..., 3:6]
    r = jnp.linalg.norm(p, axis=-1)
    return _signed_sqrt(2.0 * a_max, r - radius) + jnp.sum(p * v, -1) / r


def braking_keep_in(state, *, r_max, a_max):
    """Keep-in sphere: +-sqrt(2 a_max |r_max - |p||) - p.v/|p| -> (...) m/s."""
    p, v = state[..., :3], state[..., 3:6]
    r = jnp.linalg.norm(p, axis=-1)
    return _signed_sqrt(2.0 * a_max, r_max - r) - jnp.sum(p * v, -1) / r


def _sun_one(state, fov, a_max, sun_vel):
    pos, vel = state[:3], state[3:6]
    cone = -jnp.stack([jnp.cos(state[6]), jnp.sin(state[6]), 0.0 * state[6]])
    c = cone / jnp.linalg.norm(cone)
    w = jnp.stack([0.0, 0.0, sun_vel]).astype(state.dtype)
    th = fov / 2.0
    pc = jnp.dot(pos, c)
    pos_cone = pos - pc * c
    npc = jnp.linalg.norm(pos_cone)
    mult = jnp.cos(th) * (npc - jnp.tan(th) * pc)
    proj = pos + mult * jnp.sin(th) * c + mult * jnp.cos(th) * (pc * c - pos) / npc
    dp = pos - proj
    dv = vel - jnp.cross(w, proj)
    r = jnp.linalg.norm(pos)
    d = r * jnp.sin(jnp.arccos(jnp.dot(c, pos / r)) - th)
    safe_d = jnp.where(d == 0, 1.0, d)
    return _signed_sqrt(2.0 * a_max, d) + jnp.dot(dp, dv) / safe_d


def sun_cone(state, *, fov, a_max, sun_vel):
    """Sun keep-out cone (half-angle fov/2 about the Sun vector, rotating at sun_vel about z),
    braking form -> (...) m/s. state (..., 8)."""
    f = jnp.vectorize(lambda s: _sun_one(s, fov, a_max, sun_vel), signature="(d)->()")
    return f(state)


@functools.lru_cache(maxsize=16)
def _drift_rows(n: float, dt: float, steps: int) -> np.ndarray:
    """The closed-form CW free drift's position at t = dt..steps dt as matrices of the initial
    state -> (steps, 3, 6) float64 (inspection_1v1.py:961-974, the same expressions)."""
    t = np.linspace(dt, steps * dt, steps)
    s, c = np.sin(n * t), np.cos(n * t)
    M = np.zeros((steps, 3, 6))
    M[:, 0, 0], M[:, 0, 3], M[:, 0, 4] = 4 - 3 * c, s / n, 2 / n * (1 - c)
    M[:, 1, 0], M[:, 1, 1] = 6 * (s - n * t), 1.0
    M[:, 1, 3], M[:, 1, 4] = -2 / n * (1 - c), (4 * s - 3 * n * t) / n
    M[:, 2, 2], M[:, 2, 5] = c, s / n
    return M


def passively_safe(state, *, radius, n, dt, steps):
    """min over t = dt..steps dt of the CW free drift's distance to the chief - radius -> (...) m.

    The closed-form CW solution (inspection_1v1.py:952-975)."""
    M = jnp.asarray(_drift_rows(float(n), float(dt), int(steps)))
    x = state[..., :6]
    pos = jnp.einsum("kij,...j->...ki", M, jax.lax.stop_gradient(x))
    k = jnp.argmin(jnp.sum(pos * pos, axis=-1), axis=-1)  # the closest approach
    # the minimum is the distance at k; written as a function of x there, its gradient is
    # the min's (the one-hot at the argmin) without differentiating all the drift points
    p_k = jnp.einsum("...ij,...j->...i", M[k], x)
    return jnp.linalg.norm(p_k, axis=-1) - radius


def inspection_constraints(
    *,
    m: float = 12.0,
    n: float = 0.001027,
    chief_radius: float = 5.0,
    deputy_radius: float = 5.0,
    v0: float = 0.2,
    v1_coef: float = 2.0,
    r_max: float = 1000.0,
    fov: float = 60.0 * math.pi / 180.0,
    vel_limit: float = 1.0,
    u_max: float = 1.0,
    sun_vel: float | None = None,
) -> tuple[Constraint, ...]:
    """The peer's eight inspection constraints (the module docstring), in its order."""
    v1 = v1_coef * n
    vmax = min(vel_limit, v0 + v1 * r_max)
    a_max = u_max / m - 3 * n**2 * r_max - 2 * n * vmax
    if not a_max > 0:
        raise ValueError(
            f"inspection_constraints: the braking acceleration a_max = {a_max:g} "
            "m/s^2 must be > 0 (raise u_max or lower r_max)"
        )
    sv = -n if sun_vel is None else sun_vel
    radius = chief_radius + deputy_radius
    axes = tuple(
        Constraint(
            f"{'xyz'[i]}_vel",
            axis_speed,
            (("limit", float(vel_limit)), ("index", 3 + i)),
            alpha=(0.0, 0.1, 0.0, 0.01),
            bias=-1e-3,
        )
        for i in range(3)
    )
    return (
        Constraint(
            "rel_vel",
            relative_speed,
            (("v0", v0), ("v1", v1), ("v0_distance", 0.0), ("delta", 1e-5), ("dim", 3)),
            alpha=(0.0, 0.05, 0.0, 0.005),
            bias=-1e-3,
        ),
        Constraint(
            "sun",
            sun_cone,
            (("fov", fov), ("a_max", a_max), ("sun_vel", sv)),
            alpha=(0.0, 0.001, 0.0, 0.0001),
            bias=-1e-3,
        ),
        Constraint(
            "r_max",
            braking_keep_in,
            (("r_max", r_max), ("a_max", a_max)),
            alpha=(0.0, 0.01, 0.0, 0.001),
            bias=-1e-3,
        ),
        Constraint(
            "PSM",
            passively_safe,
            (("radius", radius), ("n", n), ("dt", 1.0), ("steps", 100)),
            alpha=(0.0, 0.01, 0.0, 0.001),
        ),
        *axes,
        Constraint(
            "chief_collision",
            braking_keep_out,
            (("radius", radius), ("a_max", a_max)),
            alpha=(0.0, 0.01, 0.0, 0.001),
        ),
    )
