"""Two-body + J2 gravity in ECI, Hill (LVLH) frame conversions, orbital elements, RK4.

Earth model: EGM96 GM, R_E and J2 from ``jaxsat.constants`` (re-exported here as MU_EARTH,
R_EARTH, J2_EARTH). J2 is zonal, so the field is axisymmetric about the ECI
z axis and needs no Earth rotation: energy (with the J2 potential) and h_z are conserved.

Hill frame H on the chief (standard LVLH): x radial outward, y along-track, z orbit normal.
C = rows [r0_hat; h_hat x r0_hat; h_hat], omega = (r0 x v0)/|r0|^2,
dr_H = C (r - r0), dv_H = C ((v - v0) - omega x (r - r0)).

All functions are pure and jit/vmap-able; ECI propagation is float64 (SPEC section 3: float32
absolute ECI states lose metres of relative position within an hour).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsat.constants import J2_EARTH, MU_EARTH, R_EARTH

__all__ = [
    "MU_EARTH",
    "R_EARTH",
    "J2_EARTH",
    "gravity_j2",
    "gravity_j2_xyz",
    "j2_potential",
    "hill_frame",
    "eci_to_hill",
    "hill_to_eci",
    "eci_rel_to_hill",
    "hill_to_eci_rel",
    "elements_to_eci",
    "rk4_step",
    "j2_relative_substeps",
    "relative_rhs",
]


def gravity_j2_xyz(x, y, z, mu=MU_EARTH, r_e=R_EARTH, j2=J2_EARTH):
    """Two-body + J2 acceleration from ECI position components (m, any equal shapes) -> m/s^2.

    a = -mu r/|r|^3 + (3/2) J2 mu R_E^2/|r|^5 [x(5z^2/r^2-1), y(5z^2/r^2-1), z(5z^2/r^2-3)],
    written as -mu/r^3 [x (1 - k(s-1)), y (1 - k(s-1)), z (1 - k(s-3))], k = 1.5 J2 (R_E/r)^2,
    s = 5 z^2/r^2 (one sqrt and one division per point).
    """
    r2 = x * x + y * y + z * z
    inv_r2 = 1.0 / r2
    inv_r = jnp.sqrt(inv_r2)
    k = (1.5 * j2 * r_e * r_e) * inv_r2
    s = 5.0 * z * z * inv_r2
    c = -mu * inv_r * inv_r2
    fxy = c * (1.0 - k * (s - 1.0))
    fz = c * (1.0 - k * (s - 3.0))
    return fxy * x, fxy * y, fz * z


def gravity_j2(r_eci, mu=MU_EARTH, r_e=R_EARTH, j2=J2_EARTH):
    """Two-body + J2 gravitational acceleration: ECI position r_eci (..., 3) m -> (..., 3) m/s^2."""
    r_eci = jnp.asarray(r_eci)
    ax, ay, az = gravity_j2_xyz(r_eci[..., 0], r_eci[..., 1], r_eci[..., 2], mu, r_e, j2)
    return jnp.stack([ax, ay, az], axis=-1)


def j2_potential(r_eci, mu=MU_EARTH, r_e=R_EARTH, j2=J2_EARTH):
    """Gravitational potential energy per mass V (a = -grad V): r_eci (..., 3) m -> (...) J/kg.

    V = -mu/r + mu J2 R_E^2 (3 z^2/r^2 - 1) / (2 r^3).
    """
    r_eci = jnp.asarray(r_eci)
    r = jnp.linalg.norm(r_eci, axis=-1)
    sin2 = (r_eci[..., 2] / r) ** 2
    return -mu / r + mu * j2 * r_e**2 * (3.0 * sin2 - 1.0) / (2.0 * r**3)


def hill_frame(chief):
    """Hill rotation and rate of a chief ECI state (..., 6) -> (C (..., 3, 3), omega (..., 3)).

    C maps ECI vectors to Hill (rows r0_hat, h_hat x r0_hat, h_hat); omega = (r0 x v0)/|r0|^2
    in ECI, rad/s.
    """
    chief = jnp.asarray(chief)
    r0, v0 = chief[..., :3], chief[..., 3:6]
    h = jnp.cross(r0, v0)
    r2 = jnp.sum(r0 * r0, axis=-1, keepdims=True)
    rhat = r0 / jnp.sqrt(r2)
    hhat = h / jnp.linalg.norm(h, axis=-1, keepdims=True)
    that = jnp.cross(hhat, rhat)
    C = jnp.stack([rhat, that, hhat], axis=-2)
    return C, h / r2


def eci_rel_to_hill(chief, d_eci):
    """Hill relative states from ECI offsets d_eci = deputy - chief: (6,), (..., 6) -> (..., 6).

    Units m and m/s. Exact inverse: ``hill_to_eci_rel``.
    """
    C, omega = hill_frame(chief)
    dr, dv = d_eci[..., :3], d_eci[..., 3:6]
    dv_rot = dv - jnp.cross(jnp.broadcast_to(omega, dr.shape), dr)
    return jnp.concatenate([dr @ C.T, dv_rot @ C.T], axis=-1)


def hill_to_eci_rel(chief, hill):
    """ECI offsets deputy - chief from Hill relative states: chief (6,), hill (..., 6) -> (..., 6).

    Units m and m/s. Exact inverse of ``eci_rel_to_hill``.
    """
    C, omega = hill_frame(chief)
    dr = hill[..., :3] @ C
    dv = hill[..., 3:6] @ C + jnp.cross(jnp.broadcast_to(omega, dr.shape), dr)
    return jnp.concatenate([dr, dv], axis=-1)


def eci_to_hill(chief, deputy):
    """Hill relative state of deputies: chief (6,), deputy (..., 6) ECI (m, m/s) -> (..., 6)."""
    chief = jnp.asarray(chief)
    return eci_rel_to_hill(chief, jnp.asarray(deputy) - chief)


def hill_to_eci(chief, hill):
    """ECI states of deputies: chief (6,) ECI, hill (..., 6) Hill relative (m, m/s) -> (..., 6).

    Exact inverse of ``eci_to_hill`` (up to float64 rounding of the absolute ECI state).
    """
    chief = jnp.asarray(chief)
    return chief + hill_to_eci_rel(chief, jnp.asarray(hill))


def elements_to_eci(a, e, inc, raan, argp, nu, *, mu=MU_EARTH):
    """ECI state (6,) (m, m/s) from classical elements: a (m), e, inc/raan/argp/nu (rad).

    Perifocal position/velocity rotated by R3(raan) R1(inc) R3(argp). No validation here
    (pure, jit-able); ``jaxsat.plants.j2.ChiefOrbit`` validates user input.
    """
    p = a * (1.0 - e * e)
    cnu, snu = jnp.cos(nu), jnp.sin(nu)
    r = p / (1.0 + e * cnu)
    r_pf = jnp.stack([r * cnu, r * snu, jnp.zeros_like(r)])
    s = jnp.sqrt(mu / p)
    v_pf = jnp.stack([-s * snu, s * (e + cnu), jnp.zeros_like(r)])
    cO, sO = jnp.cos(raan), jnp.sin(raan)
    ci, si = jnp.cos(inc), jnp.sin(inc)
    cw, sw = jnp.cos(argp), jnp.sin(argp)
    Q = jnp.array(
        [
            [cO * cw - sO * sw * ci, -cO * sw - sO * cw * ci, sO * si],
            [sO * cw + cO * sw * ci, -sO * sw + cO * cw * ci, -cO * si],
            [sw * si, cw * si, ci],
        ]
    )
    return jnp.concatenate([Q @ r_pf, Q @ v_pf])


def rk4_step(f, y, h):
    """One classical fourth-order Runge-Kutta step of y' = f(y) (y any pytree), step h (s)."""
    add = lambda a, b, c: jax.tree_util.tree_map(lambda u, v: u + c * v, a, b)
    k1 = f(y)
    k2 = f(add(y, k1, 0.5 * h))
    k3 = f(add(y, k2, 0.5 * h))
    k4 = f(add(y, k3, h))
    return jax.tree_util.tree_map(
        lambda y0, a, b, c, d: y0 + (h / 6.0) * (a + 2.0 * (b + c) + d), y, k1, k2, k3, k4
    )


def _inv_r3(x, y, z):
    """(|r|^2, 1/|r|^3) with one sqrt and one division (XLA:CPU's f64 rsqrt is ~2x slower)."""
    r2 = x * x + y * y + z * z
    return r2, 1.0 / (r2 * jnp.sqrt(r2))


def _gravity_factors(r2, i3, z, mu, r_e, j2):
    """(f_xy, f_z) with a = (f_xy x, f_xy y, f_z z), from r^2 and 1/r^3 (see gravity_j2_xyz)."""
    i1 = r2 * i3
    i2 = i1 * i1
    k = (1.5 * j2 * r_e * r_e) * i2
    s = 5.0 * z * z * i2
    c = -mu * i3
    return c * (1.0 - k * (s - 1.0)), c * (1.0 - k * (s - 3.0)), i1


def _materialize(values, one):
    """values / one with one a runtime 1.0 (exact). XLA:CPU treats division as expensive, so it
    computes each such value once instead of re-deriving the whole RK-stage chain inside every
    fused consumer (it drops optimization_barrier); this halves the J2 plant's step cost."""
    return tuple(v / one for v in values)


def _relative_rhs(y, u, inv_m, one, *, mu, r_e, j2):
    """Chief ECI + deputy ECI-offset derivatives, components (tuples of 6 arrays).

    y = (chief (6 arrays of shape ()), d (6 arrays of shape (A,))); u = Hill thrust (3 arrays (A,)),
    N; rotated to ECI with the Hill frame of the current (stage) chief state; one = runtime 1.0.
    """
    (cx, cy, cz, cvx, cvy, cvz), (dx, dy, dz, dvx, dvy, dvz) = y
    px, py, pz = cx + dx, cy + dy, cz + dz
    hx, hy, hz = cy * cvz - cz * cvy, cz * cvx - cx * cvz, cx * cvy - cy * cvx
    rc2, ic3 = _inv_r3(cx, cy, cz)
    rd2, id3 = _inv_r3(px, py, pz)
    h2, ih3 = _inv_r3(hx, hy, hz)
    fcxy, fcz, ic1 = _gravity_factors(rc2, ic3, cz, mu, r_e, j2)
    fdxy, fdz, _ = _gravity_factors(rd2, id3, pz, mu, r_e, j2)
    ir = ic1 * inv_m  # 1/(m |r0|)
    ih = h2 * ih3  # 1/|h|
    rx, ry, rz = cx * ir, cy * ir, cz * ir  # r_hat / m
    nx, ny, nz = hx * ih, hy * ih, hz * ih  # h_hat
    tx, ty, tz = ny * rz - nz * ry, nz * rx - nx * rz, nx * ry - ny * rx  # t_hat / m
    nx, ny, nz = nx * inv_m, ny * inv_m, nz * inv_m  # h_hat / m
    ux, uy, uz = u
    ax = fdxy * px - fcxy * cx + ux * rx + uy * tx + uz * nx
    ay = fdxy * py - fcxy * cy + ux * ry + uy * ty + uz * ny
    az = fdz * pz - fcz * cz + ux * rz + uy * tz + uz * nz
    ac = _materialize((fcxy * cx, fcxy * cy, fcz * cz), one)
    ad = _materialize((ax, ay, az), one)
    return (cvx, cvy, cvz) + ac, (dvx, dvy, dvz) + ad


def relative_rhs(chief, d_eci, thrust_hill, mass, *, mu=MU_EARTH, r_e=R_EARTH, j2=J2_EARTH):
    """Time derivatives of the chief ECI state (6,) and the deputy ECI offsets (A, 6) under
    constant Hill-frame thrust (A, 3) N (the ODE that ``j2_relative_substeps`` integrates)
    -> (chief_dot (6,), d_dot (A, 6)), m/s and m/s^2."""
    c = tuple(chief[..., i] for i in range(6))
    d = tuple(d_eci[..., i] for i in range(6))
    u = tuple(thrust_hill[..., i] for i in range(3))
    dc, dd = _relative_rhs((c, d), u, 1.0 / mass, 1.0, mu=mu, r_e=r_e, j2=j2)
    return jnp.stack(dc, axis=-1), jnp.stack(dd, axis=-1)


def j2_relative_substeps(
    chief, d_eci, thrust_hill, h, nsteps, mass, *, mu=MU_EARTH, r_e=R_EARTH, j2=J2_EARTH, unroll=1
):
    """RK4-propagate chief and deputies nsteps x h seconds under constant Hill-frame thrust.

    chief (6,) ECI (m, m/s); d_eci (A, 6) ECI offsets deputy - chief; thrust_hill (A, 3) N,
    rotated into ECI at every RK stage with the stage chief state; h (s) may be traced, nsteps
    static. Integrating the offset with the exact difference g(r0 + d) - g(r0) is the same RK4
    scheme as integrating absolute deputy states, without their rounding. -> (chief, d_eci).
    """
    dtype = jnp.result_type(chief, d_eci, float)
    c = tuple(chief[..., i].astype(dtype) for i in range(6))
    d = tuple(d_eci[..., i].astype(dtype) for i in range(6))
    u = tuple(thrust_hill[..., i].astype(dtype) for i in range(3))
    inv_m = 1.0 / mass
    h = jnp.asarray(h, dtype)
    r2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    one = r2 / r2  # exactly 1.0, but not a compile-time constant
    f = lambda y: _relative_rhs(y, u, inv_m, one, mu=mu, r_e=r_e, j2=j2)
    if nsteps > 0:
        c, d = jax.lax.fori_loop(0, nsteps, lambda _, y: rk4_step(f, y, h), (c, d), unroll=unroll)
    return jnp.stack(c, axis=-1), jnp.stack(d, axis=-1)
