"""Clohessy-Wiltshire relative dynamics in the Hill (LVLH) frame of a circular chief orbit.

Frame: x radial (outward), y along-track, z orbit normal. State (x, y, z, xd, yd, zd) in m, m/s.
The paper's frame has x toward Earth; it is this frame rotated 180 deg about z and the CW
equations are invariant under (x, y) -> (-x, -y).

    xdd - 2n yd - 3n^2 x = ux/m ;  ydd + 2n xd = uy/m ;  zdd + n^2 z = uz/m
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxsat.constants import MU_EARTH  # re-exported: jaxsat.dynamics.cw.MU_EARTH

__all__ = ["cw_discretize", "cw_drift", "cw_matrices", "mean_motion"]


def mean_motion(a_m: float, mu: float = MU_EARTH) -> float:
    """Mean motion of a circular orbit of semi-major axis a_m -> rad/s."""
    if not (a_m > 0):
        raise ValueError(f"semi-major axis must be > 0 m, got {a_m}")
    return math.sqrt(mu / a_m**3)


def cw_matrices(n: float, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous CW system xdot = A x + B u -> (A (6,6), B (6,3)), float64, u in N."""
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0] = 3.0 * n * n
    A[3, 4] = 2.0 * n
    A[4, 3] = -2.0 * n
    A[5, 2] = -n * n
    B = np.zeros((6, 3))
    B[3:6, :] = np.eye(3) / mass
    return A, B


def _x_minus_sin(x: float) -> float:
    """x - sin(x) without cancellation for small x (Taylor series below |x| = 1)."""
    if abs(x) >= 1.0:
        return x - math.sin(x)
    total, term, x2 = 0.0, x**3 / 6.0, x * x
    k = 3
    while abs(term) > 1e-300 and k < 40:
        total += term
        term *= -x2 / ((k + 1) * (k + 2))
        k += 2
    return total


def _one_minus_cos(x: float) -> float:
    """1 - cos(x) without cancellation."""
    return 2.0 * math.sin(0.5 * x) ** 2


def _validate(n: float, dt: float, mass: float) -> None:
    for name, v in (("n", n), ("dt", dt), ("mass", mass)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"cw_discretize: {name} must be a finite number > 0, got {v!r}")


def cw_discretize(n: float, dt: float, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold CW discretization -> (Phi (6,6), Gamma (6,3)), float64.

    x_{k+1} = Phi x_k + Gamma u_k with u in N held over dt s; n in rad/s, mass in kg.
    Closed form with the cancelling terms ((nt - sin nt), (1 - cos nt)) evaluated stably.
    """
    _validate(n, dt, mass)
    n, T = float(n), float(dt)
    x = n * T
    s, c = math.sin(x), math.cos(x)
    xms = _x_minus_sin(x)  # nT - sin nT
    omc = _one_minus_cos(x)  # 1 - cos nT

    Phi = np.array(
        [
            [4.0 - 3.0 * c, 0.0, 0.0, s / n, 2.0 * omc / n, 0.0],
            [-6.0 * xms, 1.0, 0.0, -2.0 * omc / n, (4.0 * s - 3.0 * x) / n, 0.0],
            [0.0, 0.0, c, 0.0, 0.0, s / n],
            [3.0 * n * s, 0.0, 0.0, c, 2.0 * s, 0.0],
            [-6.0 * n * omc, 0.0, 0.0, -2.0 * s, 4.0 * c - 3.0, 0.0],
            [0.0, 0.0, -n * s, 0.0, 0.0, c],
        ]
    )
    # Gamma = int_0^T Phi(t)[:, 3:6] dt / m  (the velocity columns, integrated in closed form).
    # int (4 sin nt - 3nt)/n dt = 4(1-C)/n^2 - 1.5 T^2 = (4*omc - 1.5 x^2)/n^2, written stably:
    # 4 omc - 1.5 x^2 = 0.5 x^2 - 4 (x^2/2 - omc), and x^2/2 - omc = 2((x/2)^2 - sin^2(x/2)).
    h = 0.5 * x
    sh = math.sin(h)
    d = _x_minus_sin(h) * (h + sh)  # (x/2)^2 - sin^2(x/2), stably
    yy = (0.5 * x * x - 8.0 * d) / (n * n)
    G = np.array(
        [
            [omc / n**2, 2.0 * xms / n**2, 0.0],
            [-2.0 * xms / n**2, yy, 0.0],
            [0.0, 0.0, omc / n**2],
            [s / n, 2.0 * omc / n, 0.0],
            [-2.0 * omc / n, 4.0 * s / n - 3.0 * T, 0.0],
            [0.0, 0.0, s / n],
        ]
    )
    return Phi, G / mass


def cw_drift(state, n):
    """CW unforced acceleration f(x) = [3n^2 x + 2n yd, -2n xd, -n^2 z] -> m/s^2, (...,3).

    state: (..., 6) Hill relative state (m, m/s); n: mean motion, rad/s.
    """
    x, z = state[..., 0], state[..., 2]
    xd, yd = state[..., 3], state[..., 4]
    return jnp.stack([3.0 * n * n * x + 2.0 * n * yd, -2.0 * n * xd, -n * n * z], axis=-1)
