"""J2 plant ("LINCS SIM"): nonlinear two-body + J2 in ECI, fixed-step RK4, asynchronous timing.

The chief flies the orbit of ``ChiefOrbit`` (default 500 km circular, i = 51.6 deg); deputies are
given and observed as Hill relative states (chief at the Hill origin). Internally the chief is an
absolute ECI state and each deputy an ECI offset from it, all float64, propagated together with
RK4 substeps; Hill-frame thrust is rotated into ECI at every RK stage with the stage chief state.
One ``step`` is one policy tick of ``jaxsat.plants.timing.Timing`` (jitter, latency, zero-order
hold).

Certified envelope: per RK4 substep of h s, bounds of the exact ODE flow from each of its two
nodes over the half substep on that node's side (RK4's truncation error is not in the bound).
Distances use the ECI offsets d (|d| is the Hill distance). The chief stays above
r_lo = |r_c| - |v_c| h - g(|r_c|/2) h^2/2 (|g(r)| <= mu/r^2 (1 + 6 J2 (R_E/r)^2)); a deputy
claimed within P = |d| + |d'| h + 1 m has |d''| <= A = L P + |u|/m, L = mu/rho^3 (2 + 84 J2
(R_E/rho)^2) the gravity Jacobian's norm at rho = r_lo - P (the claim closes when A h^2/2 <
1 m), and the jerk |d^(3)| <= L V + 2 L v_c + Omega_f |u|/m. The speed is |w|, w = d' - omega x d;
w' at the nodes is exact and |w''| <= |d^(3)| + |omega''| P + 2 |omega'| V + |omega| A with the
chief's |omega| <= v/r, |omega'| <= g/r + 2 v^2/r^2, |omega''| <= 7 g v/r^2 + L v/r + 10 v^3/r^3
(docs/sim_plant.md, "Certified limits between samples").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.constants import CHIEF_ALTITUDE, CHIEF_INCLINATION_DEG, DEPUTY_MASS
from jaxsat.dynamics.orbit import (
    J2_EARTH,
    MU_EARTH,
    R_EARTH,
    eci_rel_to_hill,
    elements_to_eci,
    hill_to_eci_rel,
    j2_relative_substeps,
    relative_rhs,
)
from jaxsat.params import config, require_x64
from jaxsat.plants.base import (
    Envelope,
    Plant,
    certify,
    distance_bounds,
    envelope_merge,
    envelope_of,
    speed_bound,
)
from jaxsat.plants.timing import Timing, timed_tick
from jaxsat.validation import check_positive, check_range

__all__ = ["ChiefOrbit", "J2Plant", "J2State"]


def _gravity_bound(r, mu, r_e, j2):
    """Upper bound of |g| (two-body + J2) at radius >= r: mu/r^2 (1 + 6 J2 (R_E/r)^2), m/s^2."""
    return mu / r**2 * (1.0 + 6.0 * j2 * (r_e / r) ** 2)


def _gradient_bound(r, mu, r_e, j2):
    """Upper bound of the gravity Jacobian's norm at radius >= r (1/s^2): 2 mu/r^3 (two-body,
    exact) + 84 mu J2 R_E^2 / r^5 (the J2 potential's Hessian, term by term)."""
    return mu / r**3 * (2.0 + 84.0 * j2 * (r_e / r) ** 2)


def _node_bounds(chief, d, thrust, h, mass, mu, r_e, j2):
    """Bounds over the exact flow of h s (either direction) from one RK4 node: chief (6,),
    d (A, 6) ECI offsets, thrust (A, 3) N -> (P, V, A, Jd, Jw) (A,) each (module docstring;
    inf where the bootstrap does not close)."""
    nrm = lambda x: jnp.linalg.norm(x, axis=-1)  # noqa: E731
    rc, vc = nrm(chief[:3]), nrm(chief[3:])
    hc = nrm(jnp.cross(chief[:3], chief[3:]))
    g_half = _gravity_bound(rc / 2.0, mu, r_e, j2)  # valid while |r_c| >= rc / 2
    r_lo = rc - vc * h - g_half * h * h / 2.0
    r_hi = rc + vc * h + g_half * h * h / 2.0
    G = _gravity_bound(r_lo, mu, r_e, j2)
    v_hi = vc + G * h
    hdot = r_hi * 6.0 * j2 * r_e**2 * mu / r_lo**4  # |r x a_J2|: only J2 turns h
    h_lo = hc - hdot * h
    Om = v_hi / r_lo  # |omega|, omega = r x v / r^2
    Omd = G / r_lo + 2.0 * v_hi**2 / r_lo**2
    Omdd = 7.0 * G * v_hi / r_lo**2 + _gradient_bound(r_lo, mu, r_e, j2) * v_hi / r_lo
    Omdd = Omdd + 10.0 * v_hi**3 / r_lo**3
    frame = v_hi / r_lo + hdot / h_lo  # the Hill axes' rotation rate
    P = nrm(d[:, :3]) + nrm(d[:, 3:]) * h + 1.0  # claimed |d| bound (1 m of slack)
    L = _gradient_bound(r_lo - P, mu, r_e, j2)
    U = nrm(thrust) / mass
    A = L * P + U
    ok = (r_lo > rc / 2.0) & (h_lo > 0) & (r_lo - P > 0) & (A * h * h / 2.0 < 1.0)
    A = jnp.where(ok, A, jnp.inf)
    V = nrm(d[:, 3:]) + A * h
    Jd = L * V + 2.0 * L * v_hi + frame * U
    Jw = Jd + Omdd * P + 2.0 * Omd * V + Om * A
    return P, V, A, Jd, Jw


def _hill_velocity_eci(chief, chief_dot, d, d_dot):
    """w = d' - omega x d and its time derivative (A, 3) each: the Hill velocity rotated to
    ECI (|w| = Hill speed), omega = r x v / r^2, omega' = r x a / r^2 - 2 omega (r.v) / r^2."""
    r, v, a = chief[:3], chief[3:], chief_dot[3:]
    r2 = jnp.sum(r * r)
    omega = jnp.cross(r, v) / r2
    omega_dot = jnp.cross(r, a) / r2 - 2.0 * omega * (jnp.sum(r * v) / r2)
    cross = lambda x, y: jnp.cross(jnp.broadcast_to(x, y.shape), y)  # noqa: E731
    w = d[:, 3:] - cross(omega, d[:, :3])
    return w, d_dot[:, 3:] - cross(omega_dot, d[:, :3]) - cross(omega, d[:, 3:])


def _interval(chief0, d0, chief1, d1, thrust, h, mass, mu, r_e, j2):
    """Certified extremes over one RK4 substep between nodes (chief0, d0) and (chief1, d1)
    -> (min_sep (), min_chief (A,), max_speed (A,))."""
    kw = dict(mu=mu, r_e=r_e, j2=j2)

    def node(chief, d):
        dc, dd = relative_rhs(chief, d, thrust, mass, **kw)
        return (dd[:, 3:], *_hill_velocity_eci(chief, dc, d, dd))

    a0, w0, wd0 = node(chief0, d0)
    a1, w1, wd1 = node(chief1, d1)
    b0 = _node_bounds(chief0, d0, thrust, h, mass, mu, r_e, j2)
    b1 = _node_bounds(chief1, d1, thrust, h, mass, mu, r_e, j2)
    P, V, A, Jd, Jw = (jnp.maximum(x, y) for x, y in zip(b0, b1, strict=True))
    sep, chief = distance_bounds(d0, a0, d1, a1, h, P, V, A, Jd)
    return sep, chief, speed_bound(w0, wd0, w1, wd1, h, Jw)


@jax.jit
def _substep(chief, d, env, thrust, h, mass, mu, r_e, j2):
    """One RK4 substep of h s and the envelope after it -> (chief (6,), d (A, 6), Envelope).
    One traced program for every advance of a tick (the held and the new thrust)."""
    chief1, d1 = j2_relative_substeps(chief, d, thrust, h, 1, mass, mu=mu, r_e=r_e, j2=j2)
    env = envelope_merge(env, envelope_of(eci_rel_to_hill(chief1, d1)))
    env = certify(env, _interval(chief, d, chief1, d1, thrust, h, mass, mu, r_e, j2))
    return chief1, d1, env


@config
class ChiefOrbit:
    """Chief classical elements: a (m), e, inclination/RAAN/argument of perigee/true anomaly (deg).

    Ranges: a > 0 with perigee a(1 - e) above R_E; e in [0, 1); inc_deg in [0, 180];
    raan_deg, argp_deg, nu_deg in [-360, 360].
    """

    a: float = R_EARTH + CHIEF_ALTITUDE
    e: float = 0.0
    inc_deg: float = CHIEF_INCLINATION_DEG
    raan_deg: float = 0.0
    argp_deg: float = 0.0
    nu_deg: float = 0.0

    def __post_init__(self):
        check_positive("ChiefOrbit", "a", self.a)
        check_range("ChiefOrbit", "e", self.e, 0.0, 1.0, closed=(True, False))
        check_range("ChiefOrbit", "inc_deg", self.inc_deg, 0.0, 180.0)
        for name in ("raan_deg", "argp_deg", "nu_deg"):
            check_range("ChiefOrbit", name, getattr(self, name), -360.0, 360.0)
        if self.a * (1.0 - self.e) <= R_EARTH:
            raise ValueError(
                f"ChiefOrbit: perigee radius a(1 - e) = {self.a * (1.0 - self.e):.1f} m must be "
                f"above R_E = {R_EARTH} m (a in ({R_EARTH / (1.0 - self.e):.1f}, inf) for this e)"
            )

    def eci_state(self, mu: float = MU_EARTH) -> jax.Array:
        """Chief ECI state (6,) float64, m and m/s (elements may be traced)."""
        f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
        rad = lambda v: jnp.deg2rad(f64(v))  # noqa: E731
        return elements_to_eci(
            f64(self.a),
            f64(self.e),
            rad(self.inc_deg),
            rad(self.raan_deg),
            rad(self.argp_deg),
            rad(self.nu_deg),
            mu=mu,
        )


@struct.dataclass
class J2State:
    """J2 plant state: chief ECI (6,), deputy ECI offsets (A, 6), held Hill thrust (A, 3) N,
    elapsed time (), last tick's duration () s and applied delta-v (A,) m/s; all float64;
    env: the true states' extremes over the last tick's RK4 substeps (``envelope``)."""

    chief: jax.Array
    d_eci: jax.Array
    u_held: jax.Array
    t: jax.Array
    last_dt: jax.Array
    last_dv: jax.Array
    env: Envelope


@config
class J2Plant(Plant):
    """Two-body + J2 plant with asynchronous control timing (SPEC section 3, "LINCS SIM").

    ``n`` is the chief's Keplerian mean motion sqrt(mu/a^3) (rad/s; the RTA's CW drift model),
    ``dt`` the nominal policy period (s), ``mass`` the deputy mass (kg). ``j2 = 0`` gives pure
    two-body dynamics. Computes in float64: needs ``jax_enable_x64`` (it raises otherwise).
    Data: the orbit elements, mass, mu, r_e, j2 and the timing's jitter and latency.
    """

    orbit: ChiefOrbit = ChiefOrbit()
    timing: Timing = Timing()
    mass: float = DEPUTY_MASS
    mu: float = MU_EARTH
    r_e: float = R_EARTH
    j2: float = J2_EARTH

    def __post_init__(self):
        if not isinstance(self.orbit, ChiefOrbit):
            raise ValueError(f"J2Plant.orbit must be a ChiefOrbit, got {self.orbit!r}")
        if not isinstance(self.timing, Timing):
            raise ValueError(f"J2Plant.timing must be a Timing, got {self.timing!r}")
        check_positive("J2Plant", "mass", self.mass)
        check_positive("J2Plant", "mu", self.mu)
        check_positive("J2Plant", "r_e", self.r_e)
        check_range("J2Plant", "j2", self.j2, 0.0, 1e-2)

    @property
    def n(self) -> float:
        """Chief mean motion sqrt(mu / a^3), rad/s."""
        return (self.mu / self.orbit.a**3) ** 0.5

    @property
    def dt(self) -> float:
        """Nominal policy period, s."""
        return self.timing.period

    def init(self, rel0, key=None) -> J2State:
        """State from deputies' Hill relative states rel0 (A, 6); no thrust held, t = 0."""
        require_x64("J2Plant")
        rel0 = jnp.asarray(rel0, jnp.float64)
        chief = self.orbit.eci_state(self.mu)
        zero = jnp.zeros((), jnp.float64)
        return J2State(
            chief=chief,
            d_eci=hill_to_eci_rel(chief, rel0),
            u_held=jnp.zeros(rel0.shape[:-1] + (3,), jnp.float64),
            t=zero,
            last_dt=zero,
            last_dv=jnp.zeros(rel0.shape[:-1], jnp.float64),
            env=envelope_of(rel0),
        )

    def advance(self, state: J2State, thrust, h, nsteps: int) -> J2State:
        """Propagate nsteps RK4 substeps of h s under constant Hill thrust (A, 3) N (no timing);
        state.env takes in the Hill state after every substep."""

        consts = (thrust, h, self.mass, self.mu, self.r_e, self.j2)
        chief, d, env = jax.lax.fori_loop(
            0, nsteps, lambda _, c: _substep(*c, *consts), (state.chief, state.d_eci, state.env)
        )
        return state.replace(chief=chief, d_eci=d, t=state.t + h * nsteps, env=env)

    def step(self, state: J2State, thrust, key=None) -> J2State:
        """One policy tick under Hill thrust (A, 3) N; takes effect after the latency."""
        require_x64("J2Plant")
        thrust = jnp.asarray(thrust, jnp.float64)
        t0 = state.t
        state = state.replace(env=envelope_of(self.true_state(state)))
        new, duration = timed_tick(self.timing, self.advance, state, state.u_held, thrust, key)
        lat = self.timing.latency
        dv = (
            jnp.linalg.norm(state.u_held, axis=-1) * lat
            + jnp.linalg.norm(thrust, axis=-1) * (duration - lat)
        ) / self.mass
        return new.replace(u_held=thrust, t=t0 + duration, last_dt=duration, last_dv=dv)

    def true_state(self, state: J2State) -> jax.Array:
        """Deputies' Hill relative states (A, 6), m and m/s."""
        return eci_rel_to_hill(state.chief, state.d_eci)

    def with_true_state(self, state: J2State, rel) -> J2State:
        """State with the deputies' Hill relative states replaced by rel (A, 6)."""
        return state.replace(d_eci=hill_to_eci_rel(state.chief, jnp.asarray(rel, jnp.float64)))

    def envelope(self, prev: J2State, thrust, state: J2State) -> Envelope:
        """Extremes over every RK4 substep of the last tick (its start included)."""
        return state.env

    def last_duration(self, state: J2State) -> jax.Array:
        """Duration of the last tick, s (0 before the first)."""
        return state.last_dt

    def last_delta_v(self, state: J2State) -> jax.Array:
        """Delta-v |u|/m integrated over the last tick, held and new action (A,), m/s."""
        return state.last_dv

    def deputies_eci(self, state: J2State) -> jax.Array:
        """Absolute deputy ECI states (A, 6), m and m/s."""
        return state.chief + state.d_eci
