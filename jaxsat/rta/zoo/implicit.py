"""Implicit RTA kinds: constraints along the backup controller's trajectory.

Implicit Simplex, as run-time-assurance 1.18.6 ``ImplicitSimplexModule`` (rta/simplex.py:
237-311): x_1 = the one-step prediction under the desired control (unclipped), then
int(window / dt) steps under the clipped backup; switch to the clipped backup if any constraint
(with its bias) is negative at any of those states (simplex.py:134-172).

Implicit ASIF, as ``ImplicitASIFModule`` (rta/asif.py:454-924): N = int(window / dt) + 1
points x_0 = x, x_{k+1} = step(x_k, clip(backup(x_k))) (asif.py:883-920); trajectory
sensitivities S_0 = I, S_{k+1} = S_k + dt J(x_{k+1}) S_k with J the Jacobian (jax.jacfwd) of
the unclipped closed-loop field f(x) + g(x) backup(x) (asif.py:508-564, 912-913: the peer's
explicit-Euler sensitivity, kept as it is); for each constraint h and point k the backup-CBF row

    (g_k S_k B) u >= -(g_k S_k f(x_0) + alpha(h(x_k))),   g_k = dh/dx at x_k

(asif.py:837-881; alpha without the negative branch), constraint-major (asif.py:659-682), all
points kept (the default subsample config, constraint.py:39-43, asif.py:702-765), and the box;
solved, clipped and flagged as the explicit ASIF (jaxsat.rta.zoo.explicit).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxsat.rta.zoo.backup import CWHSystem, StopLQR
from jaxsat.rta.zoo.base import ZooFilterBase, ZooInfo
from jaxsat.rta.zoo.constraints import Constraint
from jaxsat.rta.zoo.explicit import solve_rows

__all__ = ["ImplicitASIF", "ImplicitSimplex", "backup_trajectory"]


def backup_trajectory(system, backup, u_max, x0, dt: float, steps: int):
    """x_0 and ``steps`` steps under the clipped backup -> states (steps + 1, d)."""

    def body(x, _):
        x1 = system.step(x, jnp.clip(backup(x), -u_max, u_max), dt)
        return x1, x1

    _, xs = jax.lax.scan(body, x0, None, length=steps)
    return jnp.concatenate([x0[None], xs])


@dataclasses.dataclass(frozen=True)
class ImplicitSimplex(ZooFilterBase):
    """Implicit Simplex over ``constraints``: window s of backup trajectory; |u_i| <= u_max."""

    system: CWHSystem
    constraints: tuple[Constraint, ...]
    backup: StopLQR
    window: float = 5.0
    u_max: float = 1.0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.constraints)

    def _one(self, state, u_des, dt):
        x1 = self.system.step(state, u_des, dt)
        traj = backup_trajectory(
            self.system, self.backup, self.u_max, x1, dt, int(self.window / dt)
        )
        violated = jnp.stack([jnp.any(c.value(traj) < 0) for c in self.constraints])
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


@dataclasses.dataclass(frozen=True)
class ImplicitASIF(ZooFilterBase):
    """Implicit ASIF over ``constraints`` along ``window`` s of ``backup`` trajectory (the other
    fields as ExplicitASIF's)."""

    system: CWHSystem
    constraints: tuple[Constraint, ...]
    backup: StopLQR
    window: float = 5.0
    u_max: float = 1.0
    epsilon: float = 1e-2
    gamma: float = 1e12
    qp_iters: int = 50
    chunk: int = 16

    @property
    def names(self) -> tuple[str, ...]:
        return (*(c.name for c in self.constraints), "u_box")

    def sensitivities(self, traj, dt: float):
        """S_k (N, d, d): the peer's Euler recursion of the trajectory sensitivities."""
        B = self.system.g()

        def field(x):
            return self.system.f(x) + B @ self.backup(x)

        jac = jax.jacfwd(field)

        def body(S, x):
            S1 = S + dt * (jac(x) @ S)
            return S1, S1

        eye = jnp.eye(traj.shape[-1], dtype=traj.dtype)
        _, Ss = jax.lax.scan(body, eye, traj[1:])
        return jnp.concatenate([eye[None], Ss])

    def rows(self, state, dt: float):
        """The backup-CBF rows -> (G (C N, dim), h (C N,)) of G u >= h, constraint-major."""
        steps = int(self.window / dt)
        traj = backup_trajectory(self.system, self.backup, self.u_max, state, dt, steps)
        S = self.sensitivities(traj, dt)
        B = self.system.g()
        f0 = self.system.f(state)
        Gs, hs = [], []
        for c in self.constraints:
            g = c.grad(traj)  # (N, d)
            gS = jnp.einsum("nd,nde->ne", g, S)
            Gs.append(gS @ B)
            hs.append(-(gS @ f0 + c.strengthen(c.value(traj))))
        return jnp.concatenate(Gs), jnp.concatenate(hs)

    def _one(self, state, u_des, dt):
        G, h = self.rows(state, dt)
        u, row_on, box_on, violation = solve_rows(
            G, h, u_des, self.u_max, self.gamma, self.qp_iters
        )
        n_pts = int(self.window / dt) + 1
        per_c = jnp.any(row_on.reshape(len(self.constraints), n_pts), axis=1)
        active = jnp.linalg.norm(u - u_des) > self.epsilon
        out = jnp.clip(u, -self.u_max, self.u_max)
        info = ZooInfo(
            active=active,
            intervention=jnp.linalg.norm(out - u_des),
            binding=jnp.concatenate([per_c, box_on[None]]),
            values=jnp.stack([c.value(state) for c in self.constraints]),
            violation=violation,
        )
        return out, info
