"""Explicit RTA kinds: the explicit ASIF (one CBF row per constraint at the current state) and
explicit Simplex (constraints at the one-step prediction; switch to the backup).

Explicit ASIF, as run-time-assurance 1.18.6 ``ExplicitASIFModule`` (rta/asif.py:363-435): for
each constraint h, with g = dh/dx, f = A x, B the input matrix,

    row  (g B) u >= -g f - a,   a = alpha(h) if h >= 0 else alpha_negative(h) + bias_negative,

plus the actuator box u_low <= u <= u_high (asif.py:138-170); the peer minimises
1/2 |u|^2 - u_des . u (quadprog, obj_weight I, asif.py:245-249), i.e. |u - u_des|^2. Here the
same rows go to jaxsat's exact relaxed QP (jaxsat.rta.qp.solve_relaxed_qp) with a large slack
penalty gamma: where the hard QP is feasible its minimiser differs from the hard one by
O(|u - u_des| / (gamma |g B|^2)) (default gamma 1e12; docs/rta.md gives the measured gap);
where it is not (the peer then warns and passes u_des, asif.py:259-264), the relaxed QP returns
the least-squares
compromise and ``info.violation`` > 0 says so. The result is clipped to the bounds
(rta/base.py:80, 136-138); intervening is |u_qp - u_des| > epsilon (asif.py:60-75, 134).

Explicit Simplex, as ``ExplicitSimplexModule`` (rta/simplex.py:69-91, 226-234): predict one
step with the desired control (unclipped), switch to the clipped backup if any constraint
(with its bias) is negative there (simplex.py:134-172); the output is clipped to the bounds.
Latching (simplex.py:30-33, 74-83) is off at the peer's default latch_time 0, so the filter is
stateless.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from jaxsat.rta.qp import solve_relaxed_qp
from jaxsat.rta.zoo.backup import CWHSystem, StopLQR
from jaxsat.rta.zoo.base import ZooFilterBase, ZooInfo
from jaxsat.rta.zoo.constraints import Constraint

__all__ = ["ExplicitASIF", "ExplicitSimplex", "solve_rows"]


def _pad3(x):
    """(..., k) -> (..., 3) with zeros: 2D problems in jaxsat's 3-variable QP."""
    return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, 3 - x.shape[-1])])


def solve_rows(G, h, u_des, u_max, gamma, iters):
    """min |u - u_des|^2 s.t. G u >= h, |u_i| <= u_max, hard rows by a gamma slack penalty
    -> (u (k,), row active (R,) bool, box active () bool, max violation ()).

    G (R, k), h (R,), u_des (k,), k = 2 or 3."""
    k = u_des.shape[-1]
    u3 = solve_relaxed_qp(_pad3(G), h, _pad3(u_des), gamma, box=u_max, iters=iters, early_exit=True)
    u = u3[:k]
    resid = h - G @ u
    over = jnp.abs(u) - u_max
    violation = jnp.maximum(0.0, jnp.maximum(jnp.max(resid), jnp.max(over)))
    return u, resid > 0, jnp.any(over > 0), violation


@dataclasses.dataclass(frozen=True)
class ExplicitASIF(ZooFilterBase):
    """Explicit ASIF over ``constraints`` on ``system``; |u_i| <= u_max N; epsilon N the
    intervening threshold; gamma the slack penalty; qp_iters the Newton cap; chunk the states
    per vmapped chunk of a batch (jaxsat.rta.zoo.base; 0: one vmap). ``system``: a CWHSystem
    or any model with its f(state), g(), dim and state_dim (the inspection one)."""

    system: CWHSystem
    constraints: tuple[Constraint, ...]
    u_max: float = 1.0
    epsilon: float = 1e-2
    gamma: float = 1e12
    qp_iters: int = 50
    chunk: int = 64

    @property
    def names(self) -> tuple[str, ...]:
        return (*(c.name for c in self.constraints), "u_box")

    def rows(self, state):
        """The CBF rows at one state -> (G (C, dim), h (C,)) of G u >= h."""
        f = self.system.f(state)
        B = self.system.g()
        Gs, hs = [], []
        for c in self.constraints:
            g = c.grad(state)
            hv = c.value(state)
            a = jnp.where(hv < 0, c.strengthen_negative(hv) + c.bias_negative, c.strengthen(hv))
            Gs.append(g @ B)
            hs.append(-(g @ f) - a)
        return jnp.stack(Gs), jnp.stack(hs)

    def _one(self, state, u_des, dt):
        G, h = self.rows(state)
        u, row_on, box_on, violation = solve_rows(
            G, h, u_des, self.u_max, self.gamma, self.qp_iters
        )
        active = jnp.linalg.norm(u - u_des) > self.epsilon
        out = jnp.clip(u, -self.u_max, self.u_max)
        info = ZooInfo(
            active=active,
            intervention=jnp.linalg.norm(out - u_des),
            binding=jnp.concatenate([row_on, box_on[None]]),
            values=jnp.stack([c.value(state) for c in self.constraints]),
            violation=violation,
        )
        return out, info


@dataclasses.dataclass(frozen=True)
class ExplicitSimplex(ZooFilterBase):
    """Explicit Simplex over ``constraints`` with the ``backup`` controller; |u_i| <= u_max."""

    system: CWHSystem
    constraints: tuple[Constraint, ...]
    backup: StopLQR
    u_max: float = 1.0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.constraints)

    def _one(self, state, u_des, dt):
        x1 = self.system.step(state, u_des, dt)
        violated = jnp.stack([c.value(x1) < 0 for c in self.constraints])
        switch = jnp.any(violated)
        u_b = jnp.clip(self.backup(state), -self.u_max, self.u_max)
        out = jnp.clip(jnp.where(switch, u_b, u_des), -self.u_max, self.u_max)
        info = ZooInfo(
            active=switch,
            intervention=jnp.linalg.norm(out - u_des),
            binding=violated,
            values=jnp.stack([c.value(state) for c in self.constraints]),
            violation=jnp.zeros(()),
        )
        return out, info
