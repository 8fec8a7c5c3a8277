"""The robust RTA filter's rows (``RTAParams.robust()``): sampled-data, latency-aware,
recoverable-set collision rows and disturbance margins. All rows are G u >= h, u in N.

Timing. The plant holds the previous action for ``latency`` s after an observation, then the
new one until the next tick's action takes effect: the new action acts over an interval of
up to tau = dt + jitter s. The filter therefore

1. predicts every agent's state at actuation, x_a = x + latency (v, f(x) + u_held / m) to
   second order (``predict``), and evaluates every row there;
2. guards the speed over the whole held interval: |v_a + s a|^2 is convex in s, so
   |v_a + tau a| <= V for the interval's end (and |v_a| <= V from the previous tick) keeps
   every s in [0, tau]; the ball is linearised at an action and re-linearised at each pass's
   solution (``speed_passes`` QPs; each linearisation under-estimates |q|^2 by
   tau^2 |a - a_l|^2, which vanishes as the passes settle).

Recoverable set. For agent i and obstacle j (another deputy or the chief), d = p_i - p_j,
r = |d|, d_hat = d / r, w = v_i - v_j, closing speed c = -d_hat.w, the braking barrier

    h_b = r - (r_c + r_margin) - max(c, 0)^2 / (2 a_r),   a_r = a_b (chief) or 2 a_b (pair),

is the set from which braking along d_hat at a_b = brake_frac f_c / m - d_max per agent keeps
r >= r_c + r_margin (for pairs, both braking: the stopping-distance barrier of Wang, Ames and
Egerstedt, IEEE T-RO 2017). Along any trajectory, with k = max(c, 0) / a_r and
|w_perp|^2 = |w|^2 - c^2,

    dh_b/dt = -c + k (d_hat.(a_i - a_j) + |w_perp|^2 / r),

and full braking (d_hat.a_i = a_b, d_hat.a_j = -a_b) gives dh_b/dt >= 0: a start with h_b >= 0
stays recoverable. The row dh_b/dt + g_b h_b >= 0 is split between the two agents in
proportion to their braking (half each; all of it against the chief), so that agent i's row
involves only u_i:

    k d_hat.(f_i + u_i/m) - k d_max >= s_i (c - k |w_perp|^2 / r - g_b h_b),   s_i = 1/2 or 1.

It is feasible at h_b >= 0 whenever the box allows d_hat.u_i / m >= brake_frac f_c / m (any
direction: the box holds the ball of radius f_c). Held-interval (sampled-data) error: under
a constant action d^2 h_b / dt^2 <= a_r / 4 + O(c^2 / r), so h_b can fall short of its
continuous-time value by at most ~a_r tau^2 / 8 (0.27 m at tau = 1.1 s) per tick; r_margin
(0.5 m) covers it.

Disturbances. d_max (m/s^2) bounds every acceleration the CW model does not see; it reduces
the braking counted on (a_b) and enters each collision row as -k d_max, and the speed ball's
radius is V = v_c - v_margin - d_max tau. The acceleration row is the default filter's.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxsat.dynamics.cw import cw_drift
from jaxsat.rta.barriers import INERT_H, RTAParams, accel_row

__all__ = ["predict", "braking_rows", "speed_ball_row", "robust_rows", "held_interval"]


def held_interval(p: RTAParams):
    """Longest interval one action is held, s: dt + jitter."""
    return p.dt + p.jitter


def predict(rel, held, n, p: RTAParams):
    """States at actuation (A, 6): rel (A, 6) advanced latency s under held thrust (A, 3) N
    with the CW drift (constant acceleration, second order in the latency)."""
    lat = p.latency
    a = cw_drift(rel, n) + held / p.mass
    pos = rel[:, :3] + lat * rel[:, 3:] + 0.5 * lat * lat * a
    return jnp.concatenate([pos, rel[:, 3:] + lat * a], axis=-1)


def braking_rows(own, others, is_chief, n, p: RTAParams, valid=None):
    """Recoverable-set collision rows -> (G (M, 3), h (M,)). own (6,), others (M, 6),
    is_chief (M,) bool (the obstacle does not brake)."""
    a_b = p.brake_frac * p.f_c / p.mass - p.d_max
    a_r = jnp.where(is_chief, a_b, 2.0 * a_b)
    share = jnp.where(is_chief, 1.0, 0.5)
    d = own[:3] - others[:, :3]
    w = own[3:] - others[:, 3:]
    r2 = jnp.sum(d * d, -1)
    r = jnp.sqrt(jnp.where(r2 > 0, r2, 1.0))
    dh = jnp.where((r2 > 0)[:, None], d / r[:, None], 0.0)
    c = -jnp.sum(dh * w, -1)
    cp = jnp.maximum(c, 0.0)
    w_perp2 = jnp.maximum(jnp.sum(w * w, -1) - c * c, 0.0)
    hb = r - (p.r_c + p.r_margin) - p.t_react * c - cp * cp / (2.0 * a_r)
    k = p.t_react + cp / a_r
    f = cw_drift(own, n)
    G = (k / p.mass)[:, None] * dh
    h = share * (c - k * w_perp2 / r - p.g_b * hb) - k * (dh @ f) + k * p.d_max
    if valid is not None:
        G = jnp.where(valid[:, None], G, 0.0)
        h = jnp.where(valid, h, INERT_H)
    return G, h


def speed_ball_row(own, a_l, n, p: RTAParams):
    """Held-interval speed row linearised at the acceleration a_l (3,) -> (G (3,), h ()):
    |v + tau a|^2 <= V^2 with a = f + u/m, V = v_c - v_margin - d_max tau."""
    tau = held_interval(p)
    V = p.v_c - p.v_margin - p.d_max * tau
    q = own[3:] + tau * a_l
    return -q / p.mass, (q @ q - V * V) / (2.0 * tau) + q @ (cw_drift(own, n) - a_l)


def robust_rows(own, others, others_acc, own_acc, n, p: RTAParams, *, valid, is_chief, a_l):
    """All rows of one deputy at its actuation state -> (G (M+3, 3), h (M+3,)) in the
    default filter's layout [collision (M), speed (inert), acceleration, speed ball]."""
    del others_acc  # the braking barrier counts on the obstacles' own filters, not their past
    dtype = own.dtype
    Gc, hc = braking_rows(own, others, is_chief, n, p, valid)
    Ga, ha = accel_row(own, own_acc, n, p)
    Gs, hs = speed_ball_row(own, a_l, n, p)
    G = jnp.concatenate([Gc, jnp.zeros((1, 3), dtype), Ga[None], Gs[None]])
    h = jnp.concatenate([hc, jnp.full((1,), INERT_H, dtype), ha[None], hs[None]])
    return G, h
