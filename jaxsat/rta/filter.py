"""The RTA safety filter for all deputies at once (SPEC section 5): nominal -> applied thrust.

For every deputy i, with the other deputies and the chief (Hill origin, zero state and
acceleration) as obstacles:

1. roundabout bias (default on): a' = a + beta (z_hat x d_hat) for each obstacle within
   bias_range * r_c (d_hat from obstacle to agent); every constraint is still enforced;
2. first pass: u1 = argmin |u - a'|^2 + gamma3 |phi|^2 over the collision, speed, acceleration
   and thrust-box rows (barriers.py), solved exactly (qp.py);
3. discrete-time speed pass (default on): the same QP plus the one-step ZOH speed row
   linearised at the first pass's clipped acceleration a1 = f(x) + clip(u1)/m, warm-started;
4. the applied thrust is the solution clipped to the actuator box [-f_c, f_c]^3.

RTAParams.pure() (neither remedy) is the paper's filter. The filter needs only Hill states, the
CW drift (mean motion n) and accelerations, so it composes with any plant; it is a frozen
dataclass (hashable, static under jit) and a pure function of its inputs (vmap over
environments outside). Non-finite inputs never reach the plant: an agent whose own state is not
finite gets zero thrust; an agent whose nominal action, own measured acceleration or any
neighbour's state/acceleration is not finite gets the braking action -m v/dt (clipped) as its
nominal, still filtered against every finite obstacle; both are flagged in info.fault.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.dynamics.cw import cw_drift
from jaxsat.params import config, require_x64
from jaxsat.rta.barriers import (
    RTAParams,
    discrete_speed_row,
    roundabout_bias,
    rta_rows,
)
from jaxsat.rta.qp import DEFAULT_ITERS, qp_residual, solve_relaxed_qp
from jaxsat.rta.robust import predict, robust_rows

__all__ = ["RTAFilter", "RTAInfo"]


@struct.dataclass
class RTAInfo:
    """Per-deputy filter diagnostics (A = number of deputies, K = A + 3 rows + 3 box axes).

    active (A,) bool: |u - a| > active_tol (any intervention, the bias included);
    intervention (A,) N: |u - a|, applied minus nominal thrust;
    binding (A,) bool: some constraint row or box axis is violated at the QP solution
    (the slack is in use);
    slack (A, K): phi = min(0, G u - h) per row [collision with deputies 0..A-1 (self: 0),
    chief, speed, acceleration, discrete speed] then min(0, f_c - |u_k|) per axis, at the final
    QP solution u (before clipping);
    residual (A,) N: optimality residual of the final QP (qp.qp_residual);
    fault (A,) bool: a non-finite input forced the safe action.
    """

    active: jax.Array
    intervention: jax.Array
    binding: jax.Array
    slack: jax.Array
    residual: jax.Array
    fault: jax.Array


def _all_finite(x, axis=-1):
    return jnp.all(jnp.isfinite(x), axis=axis)


@config(static=("qp_iters", "qp_iters_second", "early_exit"))
class RTAFilter:
    """Batched minimum-intervention CBF filter; call as filter(rel, acc, nominal, n).

    params: RTAParams; qp_iters / qp_iters_second: Newton iteration caps of the first and the
    (warm-started) discrete-time speed pass; early_exit: stop each QP once its active set is
    self-consistent (exact minimiser; False: always run the full count, fixed work).
    A pytree: the RTAParams numbers are data (vmappable, no recompile), the rest static.
    Computes in float64: needs ``jax_enable_x64`` (it raises otherwise).
    """

    params: RTAParams = RTAParams()
    qp_iters: int = DEFAULT_ITERS
    qp_iters_second: int = DEFAULT_ITERS
    early_exit: bool = True

    def __post_init__(self):
        if not isinstance(self.early_exit, bool):
            raise ValueError(f"RTAFilter.early_exit must be a bool, got {self.early_exit!r}")
        if not isinstance(self.params, RTAParams):
            raise ValueError(f"RTAFilter.params must be an RTAParams, got {self.params!r}")
        for name in ("qp_iters", "qp_iters_second"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 100):
                raise ValueError(f"RTAFilter.{name} must be an int in [1, 100], got {v!r}")

    @property
    def latency_aware(self) -> bool:
        """True for the robust filter: the closed loop passes the held thrust (``held=``)."""
        return self.params.robust_mode

    def __call__(self, rel, acc, nominal, n, held=None):
        """(rel (A,6) Hill states, acc (A,3) measured m/s^2, nominal (A,3) N, n rad/s,
        held (A,3) N the thrust the plant still holds until the new one takes effect
        (robust filter; None: zero)) -> (thrust (A,3) N in the actuator box, RTAInfo)."""
        require_x64("RTAFilter")
        p = self.params
        rel = jnp.asarray(rel, jnp.float64)
        acc = jnp.asarray(acc, jnp.float64)
        nominal = jnp.asarray(nominal, jnp.float64)
        n = jnp.asarray(n, jnp.float64)
        A = rel.shape[0]

        # --- sanitise: nothing non-finite flows into the rows or the QP ------------------
        n_ok = jnp.isfinite(n) & (n >= 0)
        n = jnp.where(n_ok, n, 0.0)
        state_ok = _all_finite(rel) & n_ok
        acc_ok = _all_finite(acc)
        nom_ok = _all_finite(nominal)
        rel = jnp.where(state_ok[:, None], rel, 0.0)
        acc = jnp.where(acc_ok[:, None], acc, 0.0)
        nominal = jnp.where(nom_ok[:, None], nominal, 0.0)
        obst_ok = jnp.concatenate([state_ok & acc_ok, jnp.ones((1,), bool)])  # deputies, chief
        others = jnp.concatenate([rel, jnp.zeros((1, 6), rel.dtype)])
        others_acc = jnp.concatenate([acc, jnp.zeros((1, 3), acc.dtype)])
        ids = jnp.arange(A + 1)
        valid = (ids[None, :] != jnp.arange(A)[:, None]) & obst_ok[None, :]  # (A, A+1)
        is_self = ids[None, :A] == jnp.arange(A)[:, None]  # (A, A)
        neighbours_ok = jnp.all(obst_ok[None, :A] | is_self, axis=1)
        fault = ~(state_ok & acc_ok & nom_ok & neighbours_ok)
        brake = jnp.clip(-p.mass * rel[:, 3:] / p.dt, -p.f_c, p.f_c)
        a_nom = jnp.where(fault[:, None], brake, nominal)

        if p.robust_mode:  # every row at the predicted states at actuation
            held = jnp.zeros_like(nominal) if held is None else jnp.asarray(held, jnp.float64)
            held = jnp.where(_all_finite(held)[:, None], jnp.clip(held, -p.f_c, p.f_c), 0.0)
            rel = predict(rel, held, n, p)
            others = jnp.concatenate([rel, jnp.zeros((1, 6), rel.dtype)])
        u, G, h, res = jax.vmap(self._one, in_axes=(0, None, 0, 0, 0, None))(
            rel, (others, others_acc), acc, a_nom, valid, n
        )
        thrust = jnp.clip(u, -p.f_c, p.f_c)
        u_ok = _all_finite(thrust) & state_ok
        fault = fault | ~_all_finite(thrust)
        thrust = jnp.where(u_ok[:, None], thrust, 0.0)

        slack_rows = jnp.minimum(0.0, jnp.sum(G * u[:, None, :], -1) - h)
        slack_box = jnp.minimum(0.0, p.f_c - jnp.abs(u))
        slack = jnp.concatenate([slack_rows, slack_box], axis=1)
        slack = jnp.where(u_ok[:, None], slack, 0.0)
        intervention = jnp.linalg.norm(thrust - nominal, axis=-1)
        info = RTAInfo(
            active=(intervention > p.active_tol) | fault,
            intervention=intervention,
            binding=jnp.any(slack < 0, axis=1),
            slack=slack,
            residual=jnp.where(u_ok, res, 0.0),
            fault=fault,
        )
        return thrust, info

    def _one(self, own, obstacles, own_acc, a_nom, valid, n):
        """One deputy -> (u (3,) QP solution, G (K,3), h (K,) final rows, residual ()).

        obstacles: (states (M, 6), accelerations (M, 3)) of the other deputies and the chief."""
        others, others_acc = obstacles
        p = self.params
        a = a_nom
        if p.roundabout:
            a = a + roundabout_bias(own, others, p, valid)
        if p.robust_mode:
            return self._one_robust(own, obstacles, own_acc, a, valid, n)
        G, h = rta_rows(own, others, others_acc, own_acc, n, p, valid=valid)
        u = solve_relaxed_qp(
            G, h, a, p.gamma3, box=p.f_c, iters=self.qp_iters, early_exit=self.early_exit
        )
        if p.discrete_speed:
            a1 = cw_drift(own, n) + jnp.clip(u, -p.f_c, p.f_c) / p.mass
            Gd, hd = discrete_speed_row(own, a1, n, p)
            G, h = G.at[-1].set(Gd), h.at[-1].set(hd)
            u = solve_relaxed_qp(
                G,
                h,
                a,
                p.gamma3,
                box=p.f_c,
                u0=u,
                iters=self.qp_iters_second,
                early_exit=self.early_exit,
            )
        res = qp_residual(G, h, a, p.gamma3, u, box=p.f_c)
        return u, G, h, res

    def _one_robust(self, own, obstacles, own_acc, a, valid, n):
        """The robust filter's passes (jaxsat.rta.robust): the held-interval speed ball
        linearised at the biased nominal, then re-linearised at each pass's solution."""
        others, others_acc = obstacles
        p = self.params
        is_chief = jnp.arange(others.shape[0]) == others.shape[0] - 1
        f = cw_drift(own, n)
        u = a
        for k in range(p.speed_passes):
            a_l = f + jnp.clip(u, -p.f_c, p.f_c) / p.mass
            G, h = robust_rows(
                own, others, others_acc, own_acc, n, p, valid=valid, is_chief=is_chief, a_l=a_l
            )
            u = solve_relaxed_qp(
                G,
                h,
                a,
                p.gamma3,
                box=p.f_c,
                u0=None if k == 0 else u,
                iters=self.qp_iters if k == 0 else self.qp_iters_second,
                early_exit=self.early_exit,
            )
        res = qp_residual(G, h, a, p.gamma3, u, box=p.f_c)
        return u, G, h, res
