"""Multi-deputy zoo filters: deputy-deputy collision and deputy PSM, batched over agents.

As run-time-assurance 1.18.6's multi-agent inspection (zoo/cwh/inspection_3d.py; line numbers
below are that file's): each deputy filters its own control on the joint state with itself
first and the others after it in their order (``CombinedInspectionRTA.get_agent_state``,
lines 523-528), the model f(x) = blockdiag(A) x (every deputy drifts), g = [B; 0 ...] (only its
own thrust, lines 118-127, 245-251), one explicit-ASIF QP per deputy (lines 511-521). Here the
deputies' QPs are one vmap (no loop over deputies). Per other deputy j (1..A-1 in that order):

- ``deputy_collision_j``: +-sqrt(4 a_max |(|dp| - R)|) + dp.dv/|dp|, dp = p_0 - p_j,
  dv = v_0 - v_j, R the collision radius (2 deputy radii), alpha [0, 0.01, 0, 0.001]
  (``ConstraintCWHDeputyCollision``, lines 300-372, created at lines 222-224; 4 a_max: both
  deputies brake);
- ``deputy_PSM_j``: the passively safe maneuver between two deputies, min over t = 1..100 s of
  the distance between their closed-form CW free drifts minus R, alpha [0, 0.01, 0, 0.001]
  (``ConstraintPSMDeputy``, lines 375-474, created at lines 235-242). The CW drift is linear,
  so the difference of the two drifts is the drift of x_0 - x_j: ``passively_safe`` of the
  relative state. The peer's radius there is chief_radius + deputy_radius (line 236), equal
  to 2 deputy radii at its defaults (5 m each); here it is R.

The joint state is (..., 6 A); the constraints take it and index the deputies (static).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxsat.rta.zoo.backup import CWHSystem
from jaxsat.rta.zoo.constraints import Constraint
from jaxsat.rta.zoo.explicit import ExplicitASIF
from jaxsat.rta.zoo.inspection import _signed_sqrt, passively_safe

__all__ = [
    "MultiDeputySystem",
    "MultiAgentFilter",
    "agent_views",
    "deputy_collision",
    "deputy_constraints",
    "deputy_psm",
]


def deputy_collision(state, *, index, radius, a_max):
    """Deputy-deputy braking keep-out +-sqrt(4 a_max |(|dp| - R)|) + dp.dv/|dp| -> (...) m/s.

    state (..., 6 A) m, m/s: own deputy first; index: the other deputy's slot (>= 1)."""
    i = 6 * index
    dp = state[..., 0:3] - state[..., i : i + 3]
    dv = state[..., 3:6] - state[..., i + 3 : i + 6]
    r = jnp.linalg.norm(dp, axis=-1)
    return _signed_sqrt(4.0 * a_max, r - radius) + jnp.sum(dp * dv, -1) / r


def deputy_psm(state, *, index, radius, n, dt, steps):
    """min over t = dt..steps dt of |drift(x_0)(t) - drift(x_index)(t)| - radius -> (...) m.

    state (..., 6 A); the CW free drift in closed form (``passively_safe`` of x_0 - x_index)."""
    i = 6 * index
    rel = state[..., 0:6] - state[..., i : i + 6]
    return passively_safe(rel, radius=radius, n=n, dt=dt, steps=steps)


def deputy_constraints(
    num_deputies: int, *, radius: float, a_max: float, n: float, psm_steps: int = 100
) -> tuple[Constraint, ...]:
    """deputy_collision_j and deputy_PSM_j for j = 1..num_deputies - 1 (the peer's order,
    collision then PSM per deputy; inspection_3d.py:221-242)."""
    out = []
    for j in range(1, num_deputies):
        out.append(
            Constraint(
                f"deputy_collision_{j}",
                deputy_collision,
                (("index", j), ("radius", float(radius)), ("a_max", float(a_max))),
                alpha=(0.0, 0.01, 0.0, 0.001),
            )
        )
        out.append(
            Constraint(
                f"deputy_PSM_{j}",
                deputy_psm,
                (
                    ("index", j),
                    ("radius", float(radius)),
                    ("n", float(n)),
                    ("dt", 1.0),
                    ("steps", int(psm_steps)),
                ),
                alpha=(0.0, 0.01, 0.0, 0.001),
            )
        )
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class MultiDeputySystem:
    """A deputies' joint CW model seen by one deputy: state (..., 6 A) (own first), control
    (..., 3) N of the own deputy only."""

    cw: CWHSystem
    num_deputies: int

    @property
    def dim(self) -> int:
        return 3

    @property
    def state_dim(self) -> int:
        return 6 * self.num_deputies

    def f(self, state):
        """blockdiag(A) x -> (..., 6 A): every deputy drifts."""
        x = state.reshape(*state.shape[:-1], self.num_deputies, 6)
        return self.cw.f(x).reshape(state.shape)

    def g(self):
        """[B; 0; ...] (6 A, 3)."""
        return jnp.concatenate([self.cw.g(), jnp.zeros((6 * (self.num_deputies - 1), 3))])


def _orders(A: int) -> np.ndarray:
    """Agent i's view: [i, then the others in order] (A, A) int."""
    return np.array([[i, *[j for j in range(A) if j != i]] for i in range(A)])


def agent_views(state, A: int):
    """Per-agent joint states (..., A, 6) -> (..., A, 6 A): agent i's own state first."""
    idx = jnp.asarray(_orders(A))
    return state[..., idx, :].reshape(*state.shape[:-2], A, 6 * A)


@dataclasses.dataclass(frozen=True)
class MultiAgentFilter:
    """One explicit ASIF per deputy on its joint view (module docstring), all deputies in one
    batch: ``filt(state (..., A, 6), u_des (..., A, 3), step_size) -> (u (..., A, 3), info)``
    with info per deputy (..., A). ``system`` is the deputies' own CW model."""

    asif: ExplicitASIF

    @property
    def num_deputies(self) -> int:
        return self.asif.system.num_deputies

    @property
    def system(self) -> CWHSystem:
        return self.asif.system.cw

    @property
    def names(self) -> tuple[str, ...]:
        return self.asif.names

    def __call__(self, state, u_des, step_size):
        A = self.num_deputies
        state = jnp.asarray(state, jnp.float64)
        if state.ndim < 2 or state.shape[-2:] != (A, 6):
            raise ValueError(
                f"MultiAgentFilter: state must be (..., {A}, 6) for its {A} deputies, "
                f"got {state.shape}"
            )
        return self.asif(agent_views(state, A), u_des, step_size)
