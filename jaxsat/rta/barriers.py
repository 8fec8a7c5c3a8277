"""RTA constraint rows (SPEC section 5) as pure functions, in the form G u >= h, u in N.

Hill frame, SI units. For deputy i with Hill state x_i = (dr_i, dv_i) (6,), CW drift
f(x) = [3n^2 x + 2n yd, -2n xd, -n^2 z] and acceleration f(x_i) + u/m:

- collision with every other agent j (the chief is j = 0 with zero state and acceleration):
  h = (|dr_i - dr_j|^2 - r_c^2)/2, hd = d.w (d = dr_i - dr_j, w = dv_i - dv_j),
  hdd = |w|^2 - d.acc_j + d.(f_i + u/m); row hdd + (g0 + g1) hd + g0 g1 h >= 0
- speed: b = (v_c^2 - |dv_i|^2)/2, bd = -dv_i.(f_i + u/m); row bd + g2 b >= 0
  (the paper prints g2 * bd, a typo: the class-K term acts on b itself)
- acceleration: a_c^2 - acc_meas_i.(f_i + u/m) >= 0
- thrust box: f_c - |u_k| >= 0, two linear rows per axis
- discrete-time speed (second pass, a1 = the first pass's clipped acceleration):
  -(dv_i + dt a1).(f_i + u/m) + (dt/2)|a1|^2 + g2 b >= 0, the one-step ZOH speed growth
  (|v + dt a|^2 = |v|^2 + 2 dt v.a + dt^2 |a|^2) linearised at a1.

Rows are ordered [collision (M), speed, acceleration, discrete speed (1)] (+ box (6) with
include_box=True; the filter passes the box to the solver, which treats it in closed form). An
unused row is inert padding (G = 0, h = -1: 0 >= -1 always holds), so shapes are static.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from jaxsat.constants import A_C, DEPUTY_MASS, DT, F_C, MAX_HILL_RANGE, R_C, RTA_PRESET_NAMES, V_C
from jaxsat.dynamics.cw import cw_drift
from jaxsat.params import config
from jaxsat.validation import check_positive, check_range

__all__ = [
    "RTAParams",
    "RTA_PRESETS",
    "INERT_H",
    "accel_row",
    "box_rows",
    "collision_rows",
    "discrete_speed_row",
    "num_rows",
    "roundabout_bias",
    "rta_rows",
    "speed_row",
]

INERT_H = -1.0  # h of a padding row (G = 0): never active
RTA_PRESETS = RTA_PRESET_NAMES  # RTAParams.preset(name): the paper's, ours, robust


#: Upper end of the RTA's speeds (m/s), accelerations (m/s^2), forces (N), mass (kg) and gains
RTA_LIMIT = 1.0e3


@config(static=("roundabout", "discrete_speed", "robust_mode", "speed_passes"))
class RTAParams:
    """RTA filter parameters (SI). Defaults: SPEC section 5 / the paper's Table (r_c .. f_c).

    r_c collision radius m; v_c speed limit m/s; a_c acceleration limit m/s^2; f_c per-axis
    thrust bound N; mass kg; g0, g1 collision HOCBF gains 1/s; g2 speed CBF gain 1/s; gamma3
    slack penalty; dt control period s (discrete-time speed row); roundabout: add the bias
    beta (N) along z_hat x d_hat for each obstacle within bias_range * r_c; discrete_speed:
    second pass with the discrete-time speed row. roundabout=False, discrete_speed=False is the
    paper's pure filter. active_tol (N): |u - u_nom| above it counts as an intervention.
    Data: every number; static: roundabout and discrete_speed (they add or drop a pass).

    Robust filter (``robust_mode=True``, ``RTAParams.robust()``; ``jaxsat.rta.robust``): latency,
    jitter s (the plant's timing: the filter predicts the state at actuation under the held
    action and guards the whole held interval of up to dt + jitter s); brake_frac: the share of
    f_c / m the recoverable-set (braking) barrier may count on per agent; g_b 1/s its gain;
    d_max m/s^2 the bound on what the filter's CW model does not see (it tightens every row);
    r_margin m, v_margin m/s added to r_c and taken off v_c; speed_passes (static): QP passes
    of the held-interval speed ball, each re-linearised at the last pass's action. The robust
    filter ignores g0, g1, g2 and discrete_speed.
    """

    r_c: float = R_C
    v_c: float = V_C
    a_c: float = A_C
    f_c: float = F_C
    mass: float = DEPUTY_MASS
    g0: float = 0.1
    g1: float = 0.3
    g2: float = 0.5
    gamma3: float = 1e6
    dt: float = DT
    roundabout: bool = True
    beta: float = 0.5
    bias_range: float = 2.0
    discrete_speed: bool = True
    active_tol: float = 1e-6
    robust_mode: bool = False
    latency: float = 0.0
    jitter: float = 0.0
    brake_frac: float = 0.9
    g_b: float = 0.5
    t_react: float = 0.0
    d_max: float = 0.0
    r_margin: float = 0.0
    v_margin: float = 0.0
    speed_passes: int = 3

    def __post_init__(self):
        o = "RTAParams"
        # ranges the QP computes without overflow or fault (tests/test_hardening.py runs the
        # filter at their ends): distances within the Hill-frame range, speeds, forces and
        # gains within RTA_LIMIT, the period within 100 s
        check_positive(o, "r_c", self.r_c, hi=MAX_HILL_RANGE)
        for name in ("v_c", "a_c", "f_c", "mass", "g0", "g1", "g2"):
            check_positive(o, name, getattr(self, name), hi=RTA_LIMIT)
        check_positive(o, "dt", self.dt, hi=100.0)
        check_range(o, "gamma3", self.gamma3, 1.0, 1e10)
        check_positive(o, "beta", self.beta, allow_zero=True)
        check_range(o, "bias_range", self.bias_range, 1.0, 100.0)
        check_range(o, "active_tol", self.active_tol, 0.0, 1.0)
        check_range(o, "latency", self.latency, 0.0, self.dt)
        check_range(o, "jitter", self.jitter, 0.0, self.dt, closed=(True, False))
        check_range(o, "brake_frac", self.brake_frac, 0.0, 1.0, closed=(False, True))
        check_positive(o, "g_b", self.g_b, hi=RTA_LIMIT)
        check_range(o, "t_react", self.t_react, 0.0, 10.0)
        check_range(o, "d_max", self.d_max, 0.0, 0.5 * self.brake_frac * self.f_c / self.mass)
        check_range(o, "r_margin", self.r_margin, 0.0, self.r_c)
        check_range(o, "v_margin", self.v_margin, 0.0, self.v_c, closed=(True, False))
        sp = self.speed_passes
        if not (isinstance(sp, int) and not isinstance(sp, bool) and 1 <= sp <= 10):
            raise ValueError(f"{o}.speed_passes must be an int in [1, 10], got {sp!r}")
        for name in ("roundabout", "discrete_speed", "robust_mode"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{o}.{name} must be a bool, got {getattr(self, name)!r}")
        if not math.isfinite(self.g0 * self.g1):
            raise ValueError(f"{o}.g0 * g1 must be finite")

    @classmethod
    def pure(cls, **kw) -> RTAParams:
        """The paper's filter: no roundabout bias, no discrete-time speed pass."""
        return cls(roundabout=False, discrete_speed=False, **kw)

    @classmethod
    def preset(cls, name: str, **kw) -> RTAParams:
        """RTAParams.pure(**kw), RTAParams(**kw) or RTAParams.robust(**kw) by name."""
        if name not in RTA_PRESETS:
            raise ValueError(f"RTA preset must be one of {', '.join(RTA_PRESETS)}, got {name!r}")
        return {"pure": cls.pure, "default": cls, "robust": cls.robust}[name](**kw)

    @classmethod
    def robust(cls, **kw) -> RTAParams:
        """The robust filter (docs/rta.md): latency-aware sampled-data rows over the held
        interval, the recoverable (braking) set as the collision safe set, margins for model
        error. Defaults: the SIM timing (latency 0.1 s, jitter 0.1 s) and the CW/J2 model-error
        bound d_max = 5e-3 m/s^2; ``jaxsat.rta.presets.rta_params(plant, "robust")`` fills them in
        from a plant (its timing and model-error bound)."""
        base = dict(
            robust_mode=True,
            discrete_speed=False,
            latency=0.1,
            jitter=0.1,
            d_max=5e-3,
            r_margin=0.25,
            brake_frac=0.95,
            t_react=1.1,
            v_margin=1e-3,
        )
        base.update(kw)
        return cls(**base)


def num_rows(n_obstacles: int, include_box: bool = False) -> int:
    """Rows per deputy for n_obstacles collision rows (other deputies + chief)."""
    return n_obstacles + 3 + (6 if include_box else 0)


def collision_rows(own, others, others_acc, n, p: RTAParams, valid=None):
    """HOCBF collision rows -> (G (M,3), h (M,)). own (6,), others (M,6), others_acc (M,3)."""
    f = cw_drift(own, n)
    d = own[:3] - others[:, :3]
    w = own[3:] - others[:, 3:]
    hb = 0.5 * (jnp.sum(d * d, -1) - p.r_c**2)
    hd = jnp.sum(d * w, -1)
    known = jnp.sum(w * w, -1) - jnp.sum(d * others_acc, -1) + d @ f
    G = d / p.mass
    h = -(known + (p.g0 + p.g1) * hd + p.g0 * p.g1 * hb)
    if valid is not None:
        G = jnp.where(valid[:, None], G, 0.0)
        h = jnp.where(valid, h, INERT_H)
    return G, h


def speed_row(own, n, p: RTAParams):
    """Continuous-time speed CBF row -> (G (3,), h ()): -v.(f + u/m) + g2 b >= 0."""
    v = own[3:]
    b = 0.5 * (p.v_c**2 - v @ v)
    return -v / p.mass, v @ cw_drift(own, n) - p.g2 * b


def discrete_speed_row(own, a1, n, p: RTAParams):
    """Discrete-time (ZOH, dt) speed row linearised at a1 (3,) m/s^2 -> (G (3,), h ())."""
    v = own[3:]
    b = 0.5 * (p.v_c**2 - v @ v)
    q = v + p.dt * a1
    return -q / p.mass, q @ cw_drift(own, n) - 0.5 * p.dt * (a1 @ a1) - p.g2 * b


def accel_row(own, own_acc, n, p: RTAParams):
    """Acceleration row -> (G (3,), h ()): a_c^2 - acc_meas.(f + u/m) >= 0."""
    return -own_acc / p.mass, own_acc @ cw_drift(own, n) - p.a_c**2


def box_rows(p: RTAParams, dtype=jnp.float64):
    """Thrust box rows -> (G (6,3), h (6,)): u_k >= -f_c and -u_k >= -f_c."""
    eye = jnp.eye(3, dtype=dtype)
    return jnp.concatenate([eye, -eye]), jnp.full((6,), -p.f_c, dtype)


def rta_rows(
    own, others, others_acc, own_acc, n, p: RTAParams, *, valid=None, a1=None, include_box=False
):
    """All rows of one deputy -> (G (M+3, 3), h (M+3,)) [(M+9) with box], G u >= h, u in N.

    own (6,) Hill state; others (M,6) states of the other deputies and the chief (a zero row);
    others_acc (M,3) their accelerations; own_acc (3,) measured own acceleration (m/s^2);
    n mean motion rad/s; valid (M,) optional mask of real obstacles; a1 (3,) the first pass's
    clipped acceleration to enable the discrete-time speed row (None: inert padding row);
    include_box appends the six thrust-box rows.
    """
    dtype = own.dtype
    Gc, hc = collision_rows(own, others, others_acc, n, p, valid)
    Gs, hs = speed_row(own, n, p)
    Ga, ha = accel_row(own, own_acc, n, p)
    if a1 is None:
        Gd, hd = jnp.zeros((3,), dtype), jnp.asarray(INERT_H, dtype)
    else:
        Gd, hd = discrete_speed_row(own, a1, n, p)
    G = jnp.concatenate([Gc, Gs[None], Ga[None], Gd[None]])
    h = jnp.concatenate([hc, hs[None], ha[None], hd[None]])
    if include_box:
        Gb, hb = box_rows(p, dtype)
        G, h = jnp.concatenate([G, Gb]), jnp.concatenate([h, hb])
    return G, h


def roundabout_bias(own, others, p: RTAParams, valid=None):
    """Same-handed bias (3,) N: beta z_hat x d_hat per obstacle within bias_range * r_c.

    d_hat is the unit vector from the obstacle to the agent (horizontal rotation about z).
    """
    d = own[:3] - others[:, :3]
    dist2 = jnp.sum(d * d, -1)
    near = dist2 < (p.bias_range * p.r_c) ** 2
    if valid is not None:
        near = near & valid
    safe = jnp.where(dist2 > 0, dist2, 1.0)
    dhat = d / jnp.sqrt(safe)[:, None]
    zxd = jnp.stack([-dhat[:, 1], dhat[:, 0], jnp.zeros_like(dhat[:, 0])], -1)
    return p.beta * jnp.sum(jnp.where((near & (dist2 > 0))[:, None], zxd, 0.0), 0)
