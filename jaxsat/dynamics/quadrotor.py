"""LINCS lab emulation models (SPEC section 3, "LINCS CPS"), as pure functions.

The paper's hardware in the loop: the space trajectory is scaled into a motion-capture lab, a
quadrotor tracks it, and its measured state is scaled back. Each piece is a separate model:

- lab frame: ``space_to_lab`` / ``lab_to_space`` (scale, axis assignment, lab origin)
- quadrotor translational model: ``quad_discretize`` (first-order thrust lag, linear drag; exact
  zero-order-hold discretization) and ``clip_acceleration`` (tilt / vertical limits)
- tracking controller: ``hermite_reference`` (the commanded space trajectory between two
  plant steps) and ``tracking_command`` (PD plus feed-forward)
- disturbances: ``ou_step`` (Ornstein-Uhlenbeck gust acceleration, exact discretization)
- motion capture and velocity estimation: ``mocap_push``, ``mocap_estimate`` (history of
  noisy samples, newest first; latency = sample age; velocity = backward difference over a
  window)
- lab safety filter: ``jaxsat.dynamics.lab_safety`` (walls, quad-quad distance, per-axis
  acceleration)

Lab frame L: x_L along the lab's long axis, y_L along its short axis, z_L up; the lab volume is
the box [-X/2, X/2] x [-Y/2, Y/2] x [0, Z]. Gravity is compensated by the hover thrust, so the
translational model is in terms of the net commanded acceleration. Arrays are per quadrotor
with leading axis A; all functions are jit/vmap-able (the ``*_discretize`` helper and the
dataclasses are construction-time, validated).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jaxsat.params import config
from jaxsat.validation import check_positive, check_range, check_vector

__all__ = [
    "G0",
    "LabFrame",
    "QuadParams",
    "GustParams",
    "MocapParams",
    "space_to_lab",
    "lab_to_space",
    "quad_discretize",
    "quad_step",
    "clip_acceleration",
    "hermite_reference",
    "tracking_command",
    "ou_step",
    "mocap_push",
    "mocap_estimate",
]

G0 = 9.80665  # m/s^2, standard gravity (sets the tilt-limited horizontal acceleration)


# ---------------------------------------------------------------------------------------------
# Parameter sets (construction time, validated)
# ---------------------------------------------------------------------------------------------
@config(static=("scale", "axes", "signs", "size", "origin"))
class LabFrame:
    """Space -> lab mapping and the lab volume.

    lab_pos = origin + scale * M r_H,  lab_vel = scale * M v_H, with M[axes[i], i] = signs[i]
    (default: Hill x -> lab short axis y_L, Hill y -> lab long axis x_L, Hill z -> up).
    """

    scale: float = 0.01  # lab metres per space metre (SPEC: 1/100)
    axes: tuple[int, int, int] = (1, 0, 2)  # lab axis receiving Hill x, y, z
    signs: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: tuple[float, float, float] = (15.0, 7.0, 6.0)  # lab box extent along x_L, y_L, z_L, m
    origin: tuple[float, float, float] = (0.0, 0.0, 3.0)  # lab position of the Hill origin, m

    def __post_init__(self):
        o = "LabFrame"
        check_positive(o, "scale", self.scale)
        if sorted(tuple(self.axes)) != [0, 1, 2]:
            raise ValueError(f"{o}.axes must be a permutation of (0, 1, 2), got {self.axes!r}")
        signs = check_vector(o, "signs", self.signs, (3,))
        if not np.all(np.abs(signs) == 1.0):
            raise ValueError(f"{o}.signs entries must be +1 or -1, got {self.signs!r}")
        size = check_vector(o, "size", self.size, (3,))
        if not np.all(size > 0):
            raise ValueError(f"{o}.size entries must be > 0 m, got {self.size!r}")
        org = check_vector(o, "origin", self.origin, (3,))
        if not np.all((org > self.lo) & (org < self.hi)):
            raise ValueError(
                f"{o}.origin must lie inside the lab box {self.lo.tolist()} .. "
                f"{self.hi.tolist()}, got {self.origin!r}"
            )

    @property
    def matrix(self) -> np.ndarray:
        """Signed permutation M (3, 3): lab axes from Hill axes."""
        M = np.zeros((3, 3))
        for i, (ax, sg) in enumerate(zip(self.axes, self.signs, strict=True)):
            M[ax, i] = sg
        return M

    @property
    def lo(self) -> np.ndarray:
        """Lower corner of the lab box (3,), m."""
        s = np.asarray(self.size, float)
        return np.array([-s[0] / 2, -s[1] / 2, 0.0])

    @property
    def hi(self) -> np.ndarray:
        """Upper corner of the lab box (3,), m."""
        s = np.asarray(self.size, float)
        return np.array([s[0] / 2, s[1] / 2, s[2]])


@config(static=("thrust_lag", "drag", "feedforward"))
class QuadParams:
    """Quadrotor translational model and its position-tracking controller (lab frame, SI).

    Data: the gains and acceleration limits; static: thrust_lag and drag (the exact ZOH
    discretization is built on the host from them) and feedforward."""

    thrust_lag: float = 0.07  # s, first-order lag commanded -> achieved acceleration (0: none)
    drag: float = 0.25  # 1/s, linear (rotor) drag
    tilt_max_deg: float = 20.0  # horizontal |a| <= g tan(tilt)
    accel_z_max: float = 4.0  # m/s^2, vertical |a_z| limit (collective thrust about hover)
    kp_h: float = 6.5  # 1/s^2, horizontal position gain
    kd_h: float = 4.0  # 1/s, horizontal velocity gain
    kp_v: float = 12.0  # 1/s^2, vertical position gain (stiffer: collective acts directly)
    kd_v: float = 6.0  # 1/s, vertical velocity gain
    feedforward: bool = True  # add the reference acceleration to the PD command

    def __post_init__(self):
        o = "QuadParams"
        check_positive(o, "thrust_lag", self.thrust_lag, allow_zero=True)
        check_positive(o, "drag", self.drag, allow_zero=True)
        check_range(o, "tilt_max_deg", self.tilt_max_deg, 0.0, 80.0, closed=(False, True))
        check_positive(o, "accel_z_max", self.accel_z_max)
        for f in ("kp_h", "kd_h", "kp_v", "kd_v"):
            check_positive(o, f, getattr(self, f), allow_zero=True)

    @property
    def kp(self) -> np.ndarray:
        """Per lab axis position gains (3,), 1/s^2."""
        return jnp.stack([self.kp_h, self.kp_h, self.kp_v])

    @property
    def kd(self) -> np.ndarray:
        """Per lab axis velocity gains (3,), 1/s."""
        return jnp.stack([self.kd_h, self.kd_h, self.kd_v])

    @property
    def accel_h_max(self) -> float:
        """Tilt-limited horizontal acceleration, m/s^2."""
        return G0 * jnp.tan(jnp.deg2rad(self.tilt_max_deg))


@config
class GustParams:
    """Ornstein-Uhlenbeck gust acceleration per lab axis (propwash and lab air currents)."""

    sigma_h: float = 0.04  # m/s^2, stationary std, horizontal axes (calibrated, docs/cps.md)
    sigma_v: float = 0.12  # m/s^2, stationary std, vertical axis (propwash recirculation)
    tau: float = 0.5  # s, correlation time

    def __post_init__(self):
        o = "GustParams"
        check_positive(o, "sigma_h", self.sigma_h, allow_zero=True)
        check_positive(o, "sigma_v", self.sigma_v, allow_zero=True)
        check_positive(o, "tau", self.tau)

    @property
    def sigma(self) -> np.ndarray:
        """Per lab axis stationary std (3,), m/s^2."""
        return jnp.stack([self.sigma_h, self.sigma_h, self.sigma_v])


@config(static=("latency", "ctrl_vel_window", "feedback_vel_window"))
class MocapParams:
    """Motion capture and velocity estimation (samples at the lab rate).

    Data: noise_std; static: the latency and windows (whole lab-sample counts)."""

    noise_std: float = 1.5e-4  # m, per-axis position noise (Vicon-class, ~0.15 mm)
    latency: float = 0.015  # s, capture-to-use latency (rounded to whole lab samples)
    ctrl_vel_window: float = 0.05  # s, velocity differencing window of the lab controller
    feedback_vel_window: float = 1.0  # s, velocity differencing window of the fed-back state

    def __post_init__(self):
        o = "MocapParams"
        check_positive(o, "noise_std", self.noise_std, allow_zero=True)
        check_range(o, "latency", self.latency, 0.0, 1.0)
        check_range(o, "ctrl_vel_window", self.ctrl_vel_window, 0.0, 5.0, closed=(False, True))
        check_range(
            o, "feedback_vel_window", self.feedback_vel_window, 0.0, 5.0, closed=(False, True)
        )


# ---------------------------------------------------------------------------------------------
# Lab frame
# ---------------------------------------------------------------------------------------------
def space_to_lab(rel, M, origin, scale):
    """Hill state (..., 6) m, m/s -> lab state (..., 6) m, m/s; M (3,3), origin (3,) m."""
    M = jnp.asarray(M, rel.dtype)
    pos = jnp.asarray(origin, rel.dtype) + scale * (rel[..., :3] @ M.T)
    vel = scale * (rel[..., 3:] @ M.T)
    return jnp.concatenate([pos, vel], axis=-1)


def lab_to_space(lab, M, origin, scale):
    """Lab state (..., 6) m, m/s -> Hill state (..., 6) m, m/s (inverse of space_to_lab)."""
    M = jnp.asarray(M, lab.dtype)
    r = ((lab[..., :3] - jnp.asarray(origin, lab.dtype)) / scale) @ M
    v = (lab[..., 3:] / scale) @ M
    return jnp.concatenate([r, v], axis=-1)


# ---------------------------------------------------------------------------------------------
# Quadrotor translational model
# ---------------------------------------------------------------------------------------------
def _expm_taylor(M: np.ndarray, h, h_max: float, dtype):
    """exp(M h) for a constant matrix M and a (traced) h in (0, h_max]: scaled Taylor series.

    Scaling 2^s makes |M| h / 2^s <= 1/2 for every h <= h_max; 16 terms then leave a
    truncation below 0.5^17 / 17! ~ 1e-20 (float64-exact); s squarings undo the scaling.
    """
    norm = float(np.abs(M).sum(axis=1).max()) * h_max
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = jnp.asarray(M, dtype) * (jnp.asarray(h, dtype) / 2.0**s)
    n = M.shape[0]
    E = jnp.eye(n, dtype=dtype)
    term = jnp.eye(n, dtype=dtype)
    for k in range(1, 17):
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def quad_discretize(
    thrust_lag: float, drag: float, h, h_max: float | None = None, dtype=jnp.float64
):
    """Exact ZOH step of one lab axis -> (Ad (3,3), Bd (3,2)); h s, may be traced (<= h_max).

    State (p, v, a): p' = v, v' = a - drag v + w, a' = (u - a)/thrust_lag; inputs (u, w) held
    over h s (u commanded, w gust acceleration). thrust_lag = 0 (static) means a = u (no lag).
    """
    h_max = float(h) if h_max is None else h_max
    if thrust_lag > 0:
        aug = np.zeros((5, 5))
        aug[:3, :3] = [[0.0, 1.0, 0.0], [0.0, -drag, 1.0], [0.0, 0.0, -1.0 / thrust_lag]]
        aug[:3, 3:] = [[0.0, 0.0], [0.0, 1.0], [1.0 / thrust_lag, 0.0]]
        E = _expm_taylor(aug, h, h_max, dtype)
        return E[:3, :3], E[:3, 3:]
    aug = np.zeros((4, 4))
    aug[:2, :2] = [[0.0, 1.0], [0.0, -drag]]
    aug[:2, 2:] = [[0.0, 0.0], [1.0, 1.0]]
    E = _expm_taylor(aug, h, h_max, dtype)
    Ad = jnp.zeros((3, 3), dtype).at[:2, :2].set(E[:2, :2])
    Bd = jnp.zeros((3, 2), dtype).at[:2, :].set(E[:2, 2:]).at[2, 0].set(1.0)  # a_{k+1} = u_k
    return Ad, Bd


def quad_step(x, u, w, Ad, Bd):
    """One lab substep: x (A, 3 axes, 3 [p,v,a]), u, w (A, 3) m/s^2 -> x (A, 3, 3)."""
    Ad = jnp.asarray(Ad, x.dtype)
    Bd = jnp.asarray(Bd, x.dtype)
    return x @ Ad.T + jnp.stack([u, w], axis=-1) @ Bd.T


def clip_acceleration(a, accel_h_max, accel_z_max):
    """Tilt-limited horizontal norm and vertical clip: a (..., 3) -> (..., 3), m/s^2."""
    ah = a[..., :2]
    nh = jnp.sqrt(jnp.sum(ah * ah, axis=-1, keepdims=True))
    ah = ah * jnp.minimum(1.0, accel_h_max / jnp.maximum(nh, 1e-300))
    az = jnp.clip(a[..., 2:], -accel_z_max, accel_z_max)
    return jnp.concatenate([ah, az], axis=-1)


# ---------------------------------------------------------------------------------------------
# Tracking controller
# ---------------------------------------------------------------------------------------------
def hermite_reference(p0, v0, p1, v1, T, tau):
    """Cubic Hermite reference between (p0, v0) at 0 and (p1, v1) at T -> (p, v) at tau.

    p*, v* (..., 3) m, m/s; T s; tau scalar s in [0, T]. Exact for constant acceleration.
    """
    u = tau / T
    u2, u3 = u * u, u * u * u
    p = (
        (2 * u3 - 3 * u2 + 1) * p0
        + (u3 - 2 * u2 + u) * T * v0
        + (-2 * u3 + 3 * u2) * p1
        + (u3 - u2) * T * v1
    )
    v = (
        (6 * u2 - 6 * u) * p0
        + (3 * u2 - 4 * u + 1) * T * v0
        + (-6 * u2 + 6 * u) * p1
        + (3 * u2 - 2 * u) * T * v1
    ) / T
    return p, v


def tracking_command(p_ref, v_ref, a_ff, p_meas, v_meas, *, kp, kd):
    """PD + feed-forward: a_ff + kp (p_ref - p_meas) + kd (v_ref - v_meas) -> (..., 3) m/s^2."""
    kp = jnp.asarray(kp, p_ref.dtype)
    kd = jnp.asarray(kd, p_ref.dtype)
    return a_ff + kp * (p_ref - p_meas) + kd * (v_ref - v_meas)


# ---------------------------------------------------------------------------------------------
# Disturbances and sensing
# ---------------------------------------------------------------------------------------------
def ou_step(w, sigma, tau, h, xi):
    """Exact OU update over h s: w (A, 3) m/s^2, sigma (3,) stationary std, tau s -> (A, 3).

    dw = -w/tau dt + sigma sqrt(2/tau) dW, discretized exactly; xi (A, 3) standard normals.
    """
    phi = jnp.exp(-jnp.asarray(h, w.dtype) / tau)
    sig = jnp.asarray(sigma, w.dtype) * jnp.sqrt(1.0 - phi * phi)
    return phi * w + sig * xi


def mocap_push(buf, sample):
    """Capture history, newest first: buf (A, L, k), sample (A, k) -> buf, sample at [:, 0]."""
    return jnp.concatenate([sample[:, None], buf[:, :-1]], axis=1)


def mocap_estimate(buf, delay: int, window: int, h):
    """Latest available position (age delay) and backward-difference velocity -> (A,3), (A,3).

    buf (A, L, >=3) newest first, positions in [..., :3]; delay and window in samples (static
    ints, delay + window < L); h the sample period, s.
    """
    p = buf[:, delay, :3]
    v = (p - buf[:, delay + window, :3]) / (window * h)
    return p, v


# the lab safety filter lives in its own module; re-exported here
