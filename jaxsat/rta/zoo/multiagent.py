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

``JointMultiAgentASIF`` goes beyond the peer: one QP over all deputies' thrusts (3 A
variables), each deputy's own rows on its thrust and one row per pair of each pair
constraint on both thrusts (d h / d x_i B u_i + d h / d x_j B u_j), solved by
``solve_joint_qp`` (the relaxed QP of jaxsat.rta.qp in n variables).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.params import require_x64
from jaxsat.rta.zoo.backup import CWHSystem
from jaxsat.rta.zoo.base import ZooInfo, check_step_size
from jaxsat.rta.zoo.constraints import Constraint
from jaxsat.rta.zoo.explicit import ExplicitASIF
from jaxsat.rta.zoo.inspection import _signed_sqrt, passively_safe

__all__ = [
    "JointMultiAgentASIF",
    "MultiDeputySystem",
    "MultiAgentFilter",
    "agent_views",
    "deputy_collision",
    "deputy_constraints",
    "deputy_psm",
    "solve_joint_qp",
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


def solve_joint_qp(G, h, u_des, u_max, gamma, iters):
    """min |u - u_des|^2 + gamma (|max(0, h - G u)|^2 + |max(0, |u| - u_max)|^2) -> u (n,).

    The relaxed QP of ``jaxsat.rta.qp`` in n variables (all deputies' thrusts): semismooth
    Newton on the piecewise-quadratic objective; each piece (rows with h - G u > 0, axes out
    of the box) is a ridge least-squares problem solved by Householder QR of the stacked
    matrix [sqrt(gamma) G_A; sqrt(gamma) E_box; I] (heavy rows first, never the normal
    equations), each step the best of 24 halvings along the Newton direction (F convex: a
    descent). G (R, n), h (R,), u_des (n,); ``iters`` steps (static)."""
    n = u_des.shape[-1]
    sg = jnp.sqrt(gamma)
    eye = jnp.eye(n, dtype=G.dtype)

    def objective(u):
        r = jnp.maximum(0.0, h - G @ u)
        b = jnp.maximum(0.0, jnp.abs(u) - u_max)
        return jnp.sum((u - u_des) ** 2) + gamma * (jnp.sum(r * r) + jnp.sum(b * b))

    def piece(u):
        rows = (h - G @ u > 0).astype(G.dtype)
        box = (jnp.abs(u) > u_max).astype(G.dtype)
        M = jnp.concatenate([sg * G * rows[:, None], sg * eye * box[:, None], eye])
        y = jnp.concatenate([sg * h * rows, sg * jnp.sign(u) * u_max * box, u_des])
        q, r = jnp.linalg.qr(M)
        return jax.scipy.linalg.solve_triangular(r, q.T @ y)

    ts = 0.5 ** jnp.arange(24.0)

    def step(_, u):
        d = piece(u) - u
        f = jax.vmap(lambda t: objective(u + t * d))(ts)
        k = jnp.argmin(f)
        return jnp.where(f[k] < objective(u), u + ts[k] * d, u)

    u0 = jnp.clip(u_des, -u_max, u_max)
    return jax.lax.fori_loop(0, iters, step, jax.lax.stop_gradient(u0))


def _pairs(A: int) -> np.ndarray:
    return np.array([(i, j) for i in range(A) for j in range(i + 1, A)], np.int64).reshape(-1, 2)


@dataclasses.dataclass(frozen=True)
class JointMultiAgentASIF:
    """One explicit ASIF over all deputies' thrusts jointly: each deputy's own constraints
    (``own``, on its (6,) state) and one row per pair i < j of each pair constraint (``pair``,
    on [x_i, x_j] (12,) with index 1: deputy_collision, deputy_PSM) whose gradient acts on both
    deputies' thrusts (d h / d x_i B u_i + d h / d x_j B u_j), so the two share the avoidance
    (the peer's 4 a_max braking bound assumes both brake). ``filt(state (..., A, 6), u_des
    (..., A, 3), step_size) -> (u, info)``, info per deputy: binding (..., A, C) per name
    (a pair row binds for both deputies), violation the joint QP's largest row violation."""

    cw: CWHSystem
    num_deputies: int
    own: tuple[Constraint, ...]
    pair: tuple[Constraint, ...]
    u_max: float = 1.0
    epsilon: float = 1e-2
    gamma: float = 1e12
    qp_iters: int = 30

    @property
    def system(self) -> CWHSystem:
        return self.cw

    @property
    def names(self) -> tuple[str, ...]:
        base = tuple(c.name.rsplit("_", 1)[0] for c in self.pair)
        return (*(c.name for c in self.own), *base, "u_box")

    def _alpha(self, c, hv):
        return jnp.where(hv < 0, c.strengthen_negative(hv) + c.bias_negative, c.strengthen(hv))

    def rows(self, X):
        """The joint rows at deputies' states X (A, 6) -> (G (R, 3A), h (R,), owners (R, A))."""
        A = self.num_deputies
        B = self.cw.g()
        f = self.cw.f(X)  # (A, 6)
        eye = jnp.eye(A, dtype=X.dtype)
        Gs, hs, owners = [], [], []
        for c in self.own:
            g = c.grad(X)  # (A, 6)
            a = self._alpha(c, c.value(X))
            Gs.append(jnp.einsum("ij,ik->ijk", eye, g @ B).reshape(A, 3 * A))
            hs.append(-jnp.sum(g * f, -1) - a)
            owners.append(eye)
        P = _pairs(A)
        if len(P):
            Ei, Ej = eye[P[:, 0]], eye[P[:, 1]]
            S = jnp.concatenate([X[P[:, 0]], X[P[:, 1]]], -1)  # (P, 12)
            fs = jnp.concatenate([f[P[:, 0]], f[P[:, 1]]], -1)
            for c in self.pair:
                g = c.grad(S)  # (P, 12)
                a = self._alpha(c, c.value(S))
                rows = jnp.einsum("pj,pk->pjk", Ei, g[:, :6] @ B)
                rows = rows + jnp.einsum("pj,pk->pjk", Ej, g[:, 6:] @ B)
                Gs.append(rows.reshape(len(P), 3 * A))
                hs.append(-jnp.sum(g * fs, -1) - a)
                owners.append(Ei + Ej)
        return jnp.concatenate(Gs), jnp.concatenate(hs), jnp.concatenate(owners)

    def _one(self, X, U_des, dt):
        A = self.num_deputies
        G, h, owners = self.rows(X)
        u = solve_joint_qp(G, h, U_des.reshape(-1), self.u_max, self.gamma, self.qp_iters)
        resid = h - G @ u
        over = jnp.abs(u) - self.u_max
        violation = jnp.maximum(0.0, jnp.maximum(jnp.max(resid), jnp.max(over)))
        U = jnp.clip(u, -self.u_max, self.u_max).reshape(A, 3)
        on = resid > 0  # (R,) rows in the active set, ordered per constraint block
        blocks, k = [], 0
        for _ in self.own:
            blocks.append(on[k : k + A])  # one row per deputy
            k += A
        P = len(_pairs(A))
        for _ in self.pair:
            blocks.append(jnp.any(owners[k : k + P] * on[k : k + P, None] > 0, axis=0))
            k += P
        box = jnp.any(over.reshape(A, 3) > 0, axis=-1)
        binding = jnp.stack([*blocks, box], axis=-1)  # (A, C)
        info = ZooInfo(
            active=jnp.linalg.norm(u.reshape(A, 3) - U_des, axis=-1) > self.epsilon,
            intervention=jnp.linalg.norm(U - U_des, axis=-1),
            binding=binding,
            values=jnp.stack([c.value(X) for c in self.own], axis=-1),
            violation=jnp.full((A,), violation),
        )
        return U, info

    def __call__(self, state, u_des, step_size):
        require_x64("JointMultiAgentASIF")
        dt = check_step_size(step_size)
        A = self.num_deputies
        state = jnp.asarray(state, jnp.float64)
        u_des = jnp.asarray(u_des, jnp.float64)
        if state.ndim < 2 or state.shape[-2:] != (A, 6) or u_des.shape != state.shape[:-1] + (3,):
            raise ValueError(
                f"JointMultiAgentASIF: state must be (..., {A}, 6) and u_des (..., {A}, 3), "
                f"got {state.shape} and {u_des.shape}"
            )
        lead = state.shape[:-2]
        out, info = _joint(self, state.reshape(-1, A, 6), u_des.reshape(-1, A, 3), dt)
        return out.reshape(*lead, A, 3), jax.tree.map(
            lambda a: a.reshape(*lead, *a.shape[1:]), info
        )


@functools.partial(jax.jit, static_argnums=(0, 3))
def _joint(filt, X, U, dt):
    return jax.vmap(filt._one, in_axes=(0, 0, None))(X, U, dt)
