"""The zoo's plant model and backup controller: CW dynamics in 2D or 3D and the stop-LQR.

``CWHSystem(dim, m, n)``: xdot = A x + B u with the peer's matrices (run_time_assurance 1.18.6
zoo/cwh/utils.py:7-74; the same as jaxsat.dynamics.cw.cw_matrices, whose x, y rows/columns
are the 2D system). The one-step prediction is the exact zero-order-hold map
(jaxsat.dynamics.cw.cw_discretize); the peer integrates the same linear ODE with diffrax Dopri5
at rtol = atol = 1e-5 (safe_autonomy_simulation 2.2.1 jax/ode.py:114-124), whose error over one
1 s step of these slow dynamics is far below that tolerance.

``StopLQR``: the peer's ``Docking3dStopLQRBackupController`` / ``Docking2dStopLQRBackupController``
(docking_3d.py:597-634, docking_2d.py:536-573): Q = 0.05 I, R = 1000 I,
P = scipy.linalg.solve_continuous_are(A, B, Q, R), K = R^-1 B^T P, u = -K (x - x_des) with
x_des the state with its velocity zeroed; backup controls are clipped to the control bounds
(rta/base.py:422-424).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax.numpy as jnp
import numpy as np
import scipy.linalg

from jaxsat.dynamics.cw import cw_discretize, cw_matrices

__all__ = ["CWHSystem", "StopLQR"]


def _check(owner: str, name: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
        raise ValueError(f"{owner}: {name} must be a finite number > 0, got {v!r}")
    return float(v)


@functools.lru_cache(maxsize=64)
def _matrices(dim: int, m: float, n: float) -> tuple[np.ndarray, np.ndarray]:
    A, B = cw_matrices(n, m)
    if dim == 3:
        return A, B
    idx = [0, 1, 3, 4]
    return A[np.ix_(idx, idx)], B[np.ix_(idx, [0, 1])]


@functools.lru_cache(maxsize=64)
def _zoh(dim: int, m: float, n: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    Phi, Gam = cw_discretize(n, dt, m)
    if dim == 3:
        return Phi, Gam
    idx = [0, 1, 3, 4]
    return Phi[np.ix_(idx, idx)], Gam[np.ix_(idx, [0, 1])]


@dataclasses.dataclass(frozen=True)
class CWHSystem:
    """CW relative dynamics, state (..., 2 dim) m, m/s; control (..., dim) N; mass m kg;
    mean motion n rad/s."""

    dim: int = 3
    m: float = 12.0
    n: float = 0.001027

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"CWHSystem.dim must be 2 or 3, got {self.dim!r}")
        object.__setattr__(self, "m", _check("CWHSystem", "m", self.m))
        object.__setattr__(self, "n", _check("CWHSystem", "n", self.n))

    @property
    def state_dim(self) -> int:
        return 2 * self.dim

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (d,d), B (d,dim)) float64."""
        return _matrices(self.dim, self.m, self.n)

    def f(self, state):
        """A x -> (..., d) (f of xdot = f(x) + g(x) u)."""
        A, _ = self.matrices()
        return state @ jnp.asarray(A).T

    def g(self):
        """B (d, dim) (g of xdot = f(x) + g(x) u; constant)."""
        return jnp.asarray(self.matrices()[1])

    def step(self, state, u, dt: float):
        """Exact ZOH prediction x(t + dt) with u held -> (..., d); dt static s."""
        Phi, Gam = _zoh(self.dim, self.m, self.n, float(dt))
        return state @ jnp.asarray(Phi).T + u @ jnp.asarray(Gam).T


@functools.lru_cache(maxsize=64)
def _lqr_gain(dim: int, m: float, n: float, q: float, r: float) -> np.ndarray:
    A, B = _matrices(dim, m, n)
    Q = q * np.eye(2 * dim)
    R = r * np.eye(dim)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.inv(R) @ (B.T @ P)


@dataclasses.dataclass(frozen=True)
class StopLQR:
    """The peer's stop-LQR backup: u = -K [0, v] -> (..., dim) N, unclipped (K from the CARE
    with Q = q I, R = r I on ``system``)."""

    system: CWHSystem = CWHSystem()
    q: float = 0.05
    r: float = 1000.0

    def __post_init__(self):
        object.__setattr__(self, "q", _check("StopLQR", "q", self.q))
        object.__setattr__(self, "r", _check("StopLQR", "r", self.r))

    def gain(self) -> np.ndarray:
        """K (dim, 2 dim) float64."""
        s = self.system
        return _lqr_gain(s.dim, s.m, s.n, self.q, self.r)

    def __call__(self, state):
        k = self.system.dim
        err = jnp.concatenate([jnp.zeros_like(state[..., :k]), state[..., k:]], axis=-1)
        return -(err @ jnp.asarray(self.gain()).T)
