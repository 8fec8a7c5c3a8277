"""Independent numpy references for the orbit tests (written apart from jaxsat.dynamics.orbit)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

MU = 3.986004418e14
RE = 6378136.3
J2 = 1.0826267e-3


def gravity_np(r, mu=MU, re=RE, j2=J2):
    """SPEC section 3 formula, term by term: r (..., 3) -> (..., 3)."""
    r = np.asarray(r, float)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    rn = np.sqrt(x**2 + y**2 + z**2)
    two_body = -mu * r / rn[..., None] ** 3
    f = 1.5 * j2 * mu * re**2 / rn**5
    zz = 5.0 * z**2 / rn**2
    pert = np.stack([f * x * (zz - 1.0), f * y * (zz - 1.0), f * z * (zz - 3.0)], axis=-1)
    return two_body + pert


def potential_np(r, mu=MU, re=RE, j2=J2):
    """V with a = -grad V: -mu/r + mu J2 R^2 (3 sin^2(lat) - 1)/(2 r^3)."""
    r = np.asarray(r, float)
    rn = np.linalg.norm(r, axis=-1)
    return -mu / rn + mu * j2 * re**2 * (3.0 * (r[..., 2] / rn) ** 2 - 1.0) / (2.0 * rn**3)


def rot3(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot1(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def kepler_state(a, e, inc, raan, argp, nu, mu=MU):
    """ECI state and Hill matrix from elements: Hill axes = perifocal axes turned by nu.

    Returns (state (6,), C (3, 3) ECI->Hill, omega (3,) ECI) with
    C = (R3(raan) R1(inc) R3(argp + nu))^T and the Keplerian rate sqrt(mu p)/r^2 about h_hat.
    """
    p = a * (1 - e * e)
    r = p / (1 + e * np.cos(nu))
    Q = rot3(raan) @ rot1(inc) @ rot3(argp + nu)  # columns: r_hat, theta_hat, h_hat
    vr = np.sqrt(mu / p) * e * np.sin(nu)
    vt = np.sqrt(mu / p) * (1 + e * np.cos(nu))
    state = np.concatenate([Q @ np.array([r, 0.0, 0.0]), Q @ np.array([vr, vt, 0.0])])
    omega = Q[:, 2] * np.sqrt(mu * p) / r**2
    return state, Q.T, omega


def hill_from_matrix(chief, C, omega, deputy):
    """Hill relative state with a given ECI->Hill matrix and frame rate (ECI)."""
    dr = deputy[..., :3] - chief[:3]
    dv = deputy[..., 3:] - chief[3:] - np.cross(omega, dr)
    return np.concatenate([dr @ C.T, dv @ C.T], axis=-1)


def hill_axes(chief):
    """(C ECI->Hill, omega) from a chief state, via Gram-Schmidt on (r, v)."""
    r, v = chief[:3], chief[3:]
    x = r / np.linalg.norm(r)
    yv = v - (v @ x) * x
    y = yv / np.linalg.norm(yv)
    z = np.cross(x, y)
    return np.vstack([x, y, z]), np.cross(r, v) / (r @ r)


def thrust_eci(chief, u_hill):
    """Hill-frame thrust to ECI with the Gram-Schmidt axes of the chief state."""
    C, _ = hill_axes(chief)
    return np.asarray(u_hill) @ C


def rhs_abs(t, y, n_dep, u_fn, mass, j2=J2):
    """Absolute ECI chief + n_dep deputies, thrust u_fn(t) (n_dep, 3) in Hill."""
    Y = y.reshape(n_dep + 1, 6)
    dY = np.empty_like(Y)
    dY[:, :3] = Y[:, 3:]
    dY[:, 3:] = gravity_np(Y[:, :3], j2=j2)
    u = u_fn(t)
    if u is not None:
        dY[1:, 3:] += thrust_eci(Y[0], u) / mass
    return dY.ravel()


def propagate_ref(chief, deputies, t_segments, j2=J2, mass=1.0, rtol=1e-12, atol=1e-9):
    """DOP853 on the absolute ECI equations over [(t0, t1, u_hill (A, 3) or None), ...].

    -> (chief (6,), deputies (A, 6)) ECI at the end.
    """
    deputies = np.atleast_2d(deputies)
    y = np.concatenate([chief, deputies.ravel()])
    nd = deputies.shape[0]
    for t0, t1, u in t_segments:
        sol = solve_ivp(
            rhs_abs, (t0, t1), y, method="DOP853", rtol=rtol, atol=atol,
            args=(nd, (lambda t, u=u: u), mass),
        )  # fmt: skip
        assert sol.success
        y = sol.y[:, -1]
    Y = y.reshape(nd + 1, 6)
    return Y[0], Y[1:]
