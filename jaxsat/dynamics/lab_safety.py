"""The LINCS lab's safety filter on the commanded quadrotor accelerations (braking curves for
the walls and quad-quad distance, per-axis acceleration limit), as pure functions."""

from __future__ import annotations

import jax.numpy as jnp

from jaxsat.params import config
from jaxsat.validation import check_positive

__all__ = ["SafetyParams", "braking_speed", "lab_safety_filter"]


@config(static=("enabled",))
class SafetyParams:
    """Lab safety filter (acts on the commanded lab acceleration). Data: every number."""

    wall_margin: float = 0.3  # m, filter boundary inside the lab walls
    separation: float = 0.4  # m, minimum quad-quad centre distance (physical)
    separation_margin: float = 0.2  # m, filter keeps separation + this
    accel_axis_max: float = 2.0  # m/s^2, per-axis acceleration limit
    brake_accel: float = 1.0  # m/s^2, deceleration budget of the braking curves
    response_time: float = 0.2  # s, time constant of the braking-curve velocity loop
    reaction_time: float = 0.3  # s, dead time budgeted in the braking curve (lags, loop)
    enabled: bool = True

    def __post_init__(self):
        o = "SafetyParams"
        for f in ("wall_margin", "separation", "accel_axis_max", "brake_accel", "response_time"):
            check_positive(o, f, getattr(self, f))
        check_positive(o, "reaction_time", self.reaction_time, allow_zero=True)
        check_positive(o, "separation_margin", self.separation_margin, allow_zero=True)
        if self.brake_accel > self.accel_axis_max:
            raise ValueError(
                f"SafetyParams.brake_accel must be in (0, accel_axis_max = {self.accel_axis_max}]"
                f" m/s^2, got {self.brake_accel!r}"
            )


def braking_speed(gap, brake_accel, reaction_time):
    """Largest closing speed (m/s) that can stop within gap (m): c t_r + c^2 / (2 b) = gap.

    Negative gaps (already inside the boundary) give -sqrt(2 b |gap|): move back out.
    """
    bt = brake_accel * reaction_time
    inside = -bt + jnp.sqrt(bt * bt + 2.0 * brake_accel * jnp.maximum(gap, 0.0))
    return jnp.where(gap >= 0, inside, -jnp.sqrt(2.0 * brake_accel * jnp.maximum(-gap, 0.0)))


def lab_safety_filter(p, v, a_cmd, active, *, lo, hi, sp: SafetyParams):
    """Lab RTA on the commanded accelerations -> (a (A, 3), intervened (A,) bool).

    p, v (A, 3): measured lab state, m, m/s; a_cmd (A, 3) m/s^2; active (A,) bool marks real
    quadrotors (only those constrain each other); lo, hi (3,) lab box corners, m.
    Braking curves: a closing speed c toward a boundary at gap g is limited to
    c_allow = braking_speed(g, b, reaction_time) (b = brake_accel) through the velocity loop
    a_closing <= (c_allow - c) / response_time; each quad of a pair applies it in full.
    The command is clipped to +-accel_axis_max per axis before and after the constraints.
    """
    dt = a_cmd.dtype
    b, T = sp.brake_accel, sp.response_time
    # the nominal first meets the per-axis limit, so that the constraint corrections below are
    # not undone by clipping a far-out-of-range command
    a = jnp.clip(a_cmd, -sp.accel_axis_max, sp.accel_axis_max)
    A = p.shape[0]
    # quad-quad: n_ij . a_i >= -(c_allow - c) / T, sequential projection over partners j.
    # Each quad takes the whole correction, so a pair stays safe when one of the two is held
    # by a wall (an equal split fails there: the pinned quad cannot do its half).
    if A > 1:
        d = p[:, None, :] - p[None, :, :]  # (A, A, 3) from j to i
        dist = jnp.sqrt(jnp.sum(d * d, axis=-1) + 1e-300)
        n = d / dist[..., None]
        gap = dist - (sp.separation + sp.separation_margin)
        closing = -jnp.sum(n * (v[:, None, :] - v[None, :, :]), axis=-1)
        c_allow = braking_speed(gap, b, sp.reaction_time)
        lower = -(c_allow - closing) / T
        pair = active[:, None] & active[None, :] & ~jnp.eye(A, dtype=bool)
        for j in range(A):
            nj = n[:, j]
            viol = jnp.maximum(0.0, lower[:, j] - jnp.sum(nj * a, axis=-1))
            a = a + jnp.where(pair[:, j], viol, 0.0)[:, None] * nj
    lo = jnp.asarray(lo, dt) + sp.wall_margin
    hi = jnp.asarray(hi, dt) - sp.wall_margin
    a_hi = (braking_speed(hi - p, b, sp.reaction_time) - v) / T
    a_lo = -(braking_speed(p - lo, b, sp.reaction_time) + v) / T
    a = jnp.minimum(jnp.maximum(a, a_lo), a_hi)
    a = jnp.clip(a, -sp.accel_axis_max, sp.accel_axis_max)
    a = jnp.where(active[:, None], a, a_cmd)
    intervened = jnp.any(jnp.abs(a - a_cmd) > 1e-12, axis=-1) & active
    return a, intervened
