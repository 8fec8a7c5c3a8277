"""Translational and weighted inspection (safe-autonomy-sims 4.2.3 ``Inspection-v0`` /
``WeightedInspection-v0``) as brax Envs on the closed loop.

One deputy (m = 12 kg, +-1 N per Hill axis, 10 s steps) flies around the chief at the Hill
origin under the CW dynamics (n = 0.001027 rad/s; ``jaxsat.loop.ClosedLoop`` over the exact
zero-order-hold ``CWPlant``) and inspects points on a sphere about the chief. The Sun lies in
the Hill x-y plane at (cos a, -sin a, 0) x 1.496e11 m, a = a0 + n t (it turns at -n in the
Hill frame). Its camera always looks at the chief (field of view ``fov``).

Inspected  a point p (chief radius r, camera at c, rt = |c|) is seen when
           angle(p - c, -c) <= fov / 2, p . c / rt >= r^2 / rt (the cap in view) and it is lit:
           the ray from p + 1e-5 p/|p| toward the Sun misses the sphere (the peer's
           camera.py:inspect_point, illumination.py:is_illuminated, sphere.py:sphere_intersect,
           the same formulas in the same order). Once seen, a point stays inspected.
Observation [x, y, z, vx, vy, vz, a, count, ux, uy, uz] (11,): the Sun angle, the inspected
           count and the unit vector to the nearest k-means cluster of the lit, uninspected
           points (``kmeans``); weighted adds the priority vector (3,) and the inspected weight
           (15,).
Reward     points_reward x (new points) (weighted: the new weight), -(delta_v_weight dV), a
           success term, -1 on a crash (d < crash_radius) (default: -1 out of bounds too).
End        success (count >= success_threshold; weighted: weight >= weight_threshold), crash,
           out of bounds (d > max_distance), time limit (max_time).
Status     info["status"]: 0 running, 1 success, 2 crash, 3 out of bounds, 4 timeout (the
           docking task's codes, ``jaxsat.envs.docking.STATUS_NAMES``).

``peer_compatible=True`` reproduces the peer step for step (file:line in docs/tasks.md): its
point set (the "cmu" algorithm's 99 points for 100 asked, on a 1 m sphere, inspection_v0.py:291
against its docstring's 10 m), the success reward only when exactly ``success_threshold`` = 99
points are seen, dV the change of speed weighted 1/m, the time limit t > max_time, out of
bounds and the time limit as truncations, the Sun angle unwrapped, starts from its
polar_to_cartesian with the polar angle uniform in [0, 2 pi) (full sphere, denser toward the
z axis). The default: 100 Fibonacci-lattice points (``fibonacci_directions``, the HL
inspection planner's lattice, ``jaxsat.inspection.geometry``) on the
10 m sphere, success when every point is seen (reward paid on reaching it), dV the thrusters'
delta-v sum_k |F_k| dt / m weighted 0.01 s/m, isotropic starts, the Sun angle in [0, 2 pi),
-1 and a termination out of bounds. The k-means draws are seeded from the episode's key in
both modes (the peer's use the global ``np.random``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from jaxsat.envs.docking import (
    CRASH,
    OUT_OF_BOUNDS,
    STATUS_NAMES,
    SUCCESS,
    TIMEOUT,
    _check_interval,
    _isotropic,
)
from jaxsat.loop import ClosedLoop, Controller, LoopState
from jaxsat.plants.cw import CWPlant
from jaxsat.validation import check_bool, check_int, check_positive, check_range, check_vector

__all__ = [
    "InspectionTaskParams",
    "WeightedInspectionParams",
    "InspectionEnv",
    "WeightedInspectionEnv",
    "InspectionState",
    "cmu_sphere_points",
    "fibonacci_directions",
    "point_weights",
    "sun_position",
    "inspect",
    "illuminated",
    "kmeans",
    "free_drift_min_distance",
    "SUN_DISTANCE",
]

SUN_DISTANCE = 1.496e11  # m (sun.py: Sun.SUN_DISTANCE)
PEER_RADIUS = 1.0  # m, the peer's chief radius (inspection_v0.py:291)
KMAX = 10  # the most k-means clusters: ceil(100 / 10)


@dataclasses.dataclass(frozen=True)
class InspectionTaskParams:
    """The peer's translational inspection defaults (safe-autonomy-sims 4.2.3
    ``Inspection-v0``; file:line in docs/tasks.md), SI units. ``chief_radius`` and
    ``num_points`` set the default mode's sphere; peer-compatible mode uses the peer's point
    set (99 points on 1 m). ``success_threshold`` 0: every point."""

    n: float = 0.001027  # chief mean motion, rad/s
    mass: float = 12.0  # kg
    f_c: float = 1.0  # per-axis thrust bound, N
    dt: float = 10.0  # s
    chief_radius: float = 10.0  # m
    num_points: int = 100
    crash_radius: float = 15.0  # m
    max_distance: float = 800.0  # m
    max_time: float = 12236.0  # s
    fov: float = math.pi  # rad
    points_reward: float = 0.1  # per inspected point
    success_threshold: int = 0  # points (0: all); peer-compatible: 99
    start_radius: tuple[float, float] = (50.0, 100.0)  # m
    start_speed: tuple[float, float] = (0.0, 0.8)  # m/s
    kmeans_max_iter: int = 50
    peer_compatible: bool = False
    dtype: str = "float32"

    def __post_init__(self):
        o = type(self).__name__
        for f in ("n", "mass", "f_c", "dt", "chief_radius", "crash_radius", "max_distance"):
            check_positive(o, f, getattr(self, f))
        check_positive(o, "max_time", self.max_time)
        check_positive(o, "points_reward", self.points_reward, allow_zero=True)
        check_range(o, "fov", self.fov, 0.0, 2 * math.pi, closed=(False, True))
        check_int(o, "num_points", self.num_points, 2, 1000)
        check_int(o, "success_threshold", self.success_threshold, 0, self.num_points)
        check_int(o, "kmeans_max_iter", self.kmeans_max_iter, 1, 1000)
        _check_interval(o, "start_radius", self.start_radius)
        _check_interval(o, "start_speed", self.start_speed)
        if not self.start_radius[1] < self.max_distance:
            raise ValueError(
                f"{o}.start_radius must end below max_distance = {self.max_distance}, "
                f"got {self.start_radius!r}"
            )
        if self.max_time < self.dt:
            raise ValueError(f"{o}.max_time must be >= dt = {self.dt}, got {self.max_time!r}")
        check_bool(o, "peer_compatible", self.peer_compatible)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"{o}.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def radius(self) -> float:
        """The point sphere's (and the chief's) radius, m."""
        return PEER_RADIUS if self.peer_compatible else self.chief_radius

    @property
    def threshold(self) -> int:
        """Points that make a success (the peer's 99; default: every point)."""
        if self.peer_compatible:
            return 99  # inspection_v0.py:206
        return self.success_threshold or self.num_points

    @property
    def delta_v_weight(self) -> float:
        """Weight of dV: the peer's 1/m on its change of speed (reward.py:134-162); 0.01 s/m
        on the thrusters' delta-v (the peer's later releases' scale)."""
        return 1.0 / self.mass if self.peer_compatible else 0.01

    @property
    def max_steps(self) -> int:
        """Longest episode in steps: the first t > max_time (the peer's) or t >= max_time
        (1224 both for the defaults)."""
        if self.peer_compatible:
            return math.floor(self.max_time / self.dt) + 1
        return math.ceil(self.max_time / self.dt - 1e-9)

    def check_start(self, deputy, sun_angle, owner: str = "InspectionEnv.reset_to"):
        """A start [x, y, z, vx, vy, vz] (m, m/s) and a Sun angle (rad) validated: finite,
        inside max_distance -> (float64 (6,), float)."""
        s = check_vector(owner, "deputy", deputy, (6,))
        if not np.linalg.norm(s[:3]) <= self.max_distance:
            raise ValueError(
                f"{owner}.deputy position must lie within max_distance = {self.max_distance:g} m"
                f" of the chief, got |r| = {np.linalg.norm(s[:3]):g} m"
            )
        a = check_vector(owner, "sun_angle", sun_angle, ())
        return s, float(a)


@dataclasses.dataclass(frozen=True)
class WeightedInspectionParams(InspectionTaskParams):
    """``WeightedInspection-v0``'s defaults (weighted_inspection_v0.py): starts at
    |v| ~ U[0, 0.3] m/s, success at inspected weight >= weight_threshold, points_reward per
    unit of weight."""

    start_speed: tuple[float, float] = (0.0, 0.3)
    points_reward: float = 1.0
    weight_threshold: float = 0.95

    def __post_init__(self):
        super().__post_init__()
        check_range(type(self).__name__, "weight_threshold", self.weight_threshold, 0.0, 1.0)


def fibonacci_directions(n: int, dtype=jnp.float32) -> jax.Array:
    """n unit vectors of the Fibonacci (golden-angle) lattice on the sphere (n, 3)."""
    i = jnp.arange(n, dtype=dtype) + 0.5
    polar = jnp.arccos(1.0 - 2.0 * i / n)
    azim = math.pi * (1.0 + math.sqrt(5.0)) * i
    s = jnp.sin(polar)
    return jnp.stack([jnp.cos(azim) * s, jnp.sin(azim) * s, jnp.cos(polar)], axis=-1)


def cmu_sphere_points(num_points: int, radius: float) -> np.ndarray:
    """The peer's "cmu" point set (sphere.py:points_on_sphere_cmu; 99 points for 100) ->
    (P, 3) float64 m, in its order."""
    pts = []
    a = 4.0 * math.pi * (1 / num_points)
    d = math.sqrt(a)
    m_theta = int(round(math.pi / d))
    d_theta = math.pi / m_theta
    d_phi = a / d_theta
    for m in range(m_theta):
        theta = math.pi * (m + 0.5) / m_theta
        m_phi = int(round(2.0 * math.pi * math.sin(theta) / d_phi))
        for k in range(m_phi):
            phi = 2.0 * math.pi * k / m_phi
            pts.append(
                [
                    radius * math.sin(theta) * math.cos(phi),
                    radius * math.sin(theta) * math.sin(phi),
                    radius * math.cos(theta),
                ]
            )
    return np.array(pts)


def point_weights(points, priority):
    """The peer's point weights (inspection_points.py:_generate_points): arccos of the cosine
    between -priority and each point over pi, normalized to sum 1 -> (P,)."""
    pv = -priority
    cos = points @ pv / (jnp.linalg.norm(pv) * jnp.linalg.norm(points, axis=-1))
    w = jnp.arccos(jnp.clip(cos, -1.0, 1.0)) / jnp.pi
    return w / jnp.sum(w)


def sun_position(angle):
    """The Sun's Hill position (3,) m at angle a rad (sun.py: (D cos a, -D sin a, 0))."""
    return jnp.stack(
        [SUN_DISTANCE * jnp.cos(angle), SUN_DISTANCE * -jnp.sin(angle), jnp.zeros_like(angle)]
    )


def _sphere_hit(radius, origin, direction):
    """sphere.py:sphere_intersect as a bool (..., ): the ray origin + t direction (t > 0)
    meets the sphere of `radius` about the origin (both roots positive, delta > 0)."""
    b = 2 * jnp.sum(direction * origin, -1)
    c = jnp.linalg.norm(origin, axis=-1) ** 2 - radius**2
    delta = b**2 - 4 * c
    sq = jnp.sqrt(jnp.maximum(delta, 0.0))
    t1, t2 = (-b + sq) / 2, (-b - sq) / 2
    return (delta > 0) & (t1 > 0) & (t2 > 0)


def _unit(v):
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.where(n > 0, n, 1.0)


def illuminated(points, sun, radius):
    """Lit points (P,) bool (illumination.py:is_illuminated): the ray from each point shifted
    1e-5 m outward toward the Sun sun (3,) misses the sphere."""
    shifted = points + 1e-5 * _unit(points)
    return ~_sphere_hit(radius, shifted, _unit(sun - shifted))


def inspect(points, cam, sun, radius, fov):
    """Points the camera at cam (3,) m sees now (P,) bool (camera.py:inspect_point, the
    translational camera pointing at the chief): in the field of view, on the cap in view and
    lit."""
    r_c = _unit(-cam)
    rt = jnp.linalg.norm(cam)
    h = 2 * radius * ((rt - radius) / (2 * rt))
    p_hat = cam / rt
    p = points - cam
    cos_theta = jnp.sum(_unit(p) * r_c, -1)
    in_fov = jnp.arccos(jnp.clip(cos_theta, -1.0, 1.0)) <= fov / 2
    cap = points @ p_hat >= radius - h
    return in_fov & cap & illuminated(points, sun, radius)


def kmeans(points, cand, centers, k_prev, key, max_iter: int):
    """The peer's nearest-cluster k-means (inspection_points.py:kmeans_find_nearest_cluster,
    sklearn KMeans(init, n_init=1, max_iter) = Lloyd with sklearn's stopping and empty-cluster
    rules) on the candidate points cand (P,) bool of points (P, 3).

    k = ceil(count / 10) clusters; the first k of the previous centers (K, 3) (k_prev of them;
    0: none, start from zeros), more drawn when k grew: candidates at uniform indices in
    [0, k_prev) (the peer's np.random.choice(k_prev)), from the key -> (centers (K, 3),
    k ()); no candidate: the previous ones unchanged. Empty clusters take the candidates
    farthest from their centres, farthest first (sklearn's argpartition order is
    unspecified)."""
    dt = points.dtype
    P = points.shape[0]
    K = centers.shape[0]
    m = jnp.sum(cand)
    k = jnp.minimum((m + 9) // 10, K).astype(jnp.int32)
    slot = jnp.arange(K)
    draw = jax.random.randint(key, (K,), 0, jnp.maximum(k_prev, 1))
    # the draw-th candidate in point order (the peer's list of candidates)
    pick = jnp.searchsorted(jnp.cumsum(cand), draw + 1)
    cpts = points[jnp.clip(pick, 0, P - 1)]
    init = jnp.where(
        (k_prev == 0)[None, None] | (slot[:, None] >= k),
        0.0,
        jnp.where((slot < k_prev)[:, None], centers, cpts),
    ).astype(dt)
    active = slot < k
    w = cand.astype(dt)
    nw = jnp.maximum(jnp.sum(w), 1.0)
    mean = jnp.sum(points * w[:, None], 0) / nw
    var = jnp.sum(((points - mean) ** 2) * w[:, None], 0) / nw
    tol = jnp.mean(var) * 1e-4

    def lloyd(c):
        d2 = jnp.sum((points[:, None] - c[None]) ** 2, -1)
        d2 = jnp.where(active[None], d2, jnp.inf)
        mn = jnp.min(d2, -1)
        # labels as one-hot (P, K): the first nearest centre (argmin's; a variadic reduce is
        # slow on CPU)
        eq = d2 <= mn[:, None]
        first = eq & (jnp.cumsum(eq, -1) == 1) & cand[:, None]
        one = first.astype(dt)
        counts = jnp.sum(one, 0)
        sums = one.T @ points
        # empty active clusters take the farthest candidates (sklearn _relocate_empty_clusters)
        empty = active & (counts == 0)
        dist = jnp.where(cand, mn, -jnp.inf)
        _, far = jax.lax.top_k(dist, K)  # the K farthest, farthest first (ties: lower index)
        rank = jnp.cumsum(empty) - 1
        fidx = far[jnp.clip(rank, 0, K - 1)]  # (K,) the far point of each empty cluster
        fx = points[fidx] * empty[:, None]
        lose = one[fidx] * empty[:, None].astype(dt)  # (K, K): empty cluster <- old cluster
        sums = jnp.where(empty[:, None], fx, sums - lose.T @ fx)
        counts = jnp.where(empty, 1.0, counts - jnp.sum(lose, 0))
        safe = jnp.where(counts > 0, counts, 1.0)[:, None]
        new = jnp.where((counts > 0)[:, None], sums / safe, sums)
        return jnp.where(active[:, None], new, c), first

    def cond(s):
        i, _, _, stop = s
        return (i < max_iter) & ~stop

    def body(s):
        i, c, labels_old, _ = s
        new, labels = lloyd(c)
        shift = jnp.sum((new - c) ** 2)
        stop = jnp.all(labels == labels_old) | (shift <= tol)
        return i + 1, new, labels, stop

    labels0 = jnp.ones((P, K), bool)  # matches no labelling: no strict stop at the first
    _, c, _, _ = jax.lax.while_loop(cond, body, (jnp.int32(0), init, labels0, m == 0))
    keep = m == 0  # no candidate: the clusters stay as they were
    return jnp.where(keep, centers, c), jnp.where(keep, k_prev, k)


def nearest_direction(centers, k, m, cam):
    """Unit vector (3,) to the active center nearest the camera (zeros without candidates)."""
    K = centers.shape[0]
    d = jnp.linalg.norm(cam - centers, axis=-1)
    d = jnp.where(jnp.arange(K) < k, d, jnp.inf)
    c = centers[jnp.argmin(d)]
    return jnp.where(m > 0, c / jnp.linalg.norm(c), 0.0)


#: the peer's free-drift check samples one orbit at 1 s (utils.py:closest_fft_distance); the
#: minimum is searched on that grid coarse to fine: every 32 s, then 1 s around the 4 best
_COARSE, _REFINE = 32, 4


def free_drift_min_distance(state, n: float):
    """Closest approach to the chief (m) of the free-drifting CW trajectory from state (6,)
    over one orbit, on the peer's 1 s grid t = 0, 1, ..., < 2 pi / n s (closest_fft_distance):
    its minimum over 32 s samples refined at 1 s around the 4 smallest."""
    T = int(math.ceil(2 * math.pi / n))  # np.arange(0, 2 pi / n, 1) has T samples
    dt = state.dtype

    def pos(t):
        nt = n * t
        c, s = jnp.cos(nt), jnp.sin(nt)
        x, y, z, vx, vy, vz = (state[i] for i in range(6))
        px = (4 - 3 * c) * x + s * vx / n + 2 / n * (1 - c) * vy
        py = 6 * (s - nt) * x + y - 2 / n * (1 - c) * vx + (4 * s - 3 * nt) * vy / n
        pz = z * c + vz / n * s
        return jnp.sqrt(px**2 + py**2 + pz**2)

    coarse_t = jnp.arange(0, T, _COARSE, dtype=dt)
    dc = pos(coarse_t)
    _, best = jax.lax.top_k(-dc, _REFINE)
    off = jnp.arange(-_COARSE, _COARSE + 1, dtype=dt)
    fine = coarse_t[best][:, None] + off[None]
    ok = (fine >= 0) & (fine < T)
    return jnp.min(jnp.where(ok, pos(jnp.clip(fine, 0, T - 1)), jnp.inf))


@struct.dataclass
class InspectionState:
    """brax pipeline_state: the plant state, the loop's key, acc (1, 3), held (1, 3), the
    inspected points (P,) bool, the Sun angle () rad (unwrapped), the k-means centers (K, 3)
    and their count (), the k-means key, the status code (), the episode's delta-v () m/s, the
    point weights (P,) and the priority vector (3,) (the unweighted task's: the peer
    Target's default [1, 0, 0], target.py)."""

    plant: Any
    key: jax.Array
    acc: jax.Array
    held: Any
    inspected: jax.Array
    sun: jax.Array
    centers: jax.Array
    k: jax.Array
    kkey: jax.Array
    status: jax.Array
    delta_v: jax.Array
    weights: jax.Array
    priority: jax.Array


class InspectionEnv(Env):
    """brax Env of the translational inspection task (module docstring)."""

    weighted = False
    #: a start runs the k-means from scratch (tens of Lloyd rounds, the cost of many steps):
    #: auto-resets make at most this fraction of the batch's fresh episodes per step
    #: (``jaxsat.envs.wrappers.replace_done``)
    reset_budget_fraction = 1 / 32
    reward_terms = ("observed_points", "delta_v", "success", "crash", "out_of_bounds")
    metric_names = ("success", "crash", "out_of_bounds", "timeout", "inspected")

    def __init__(self, params: InspectionTaskParams | None = None):
        self.params = p = params if params is not None else self.default_params()
        self.plant = CWPlant(n=p.n, dt=p.dt, mass=p.mass, dtype=p.dtype, increment=True)
        self.loop = ClosedLoop(self.plant, controller=Controller(f_c=p.f_c))
        self._dtype = jnp.dtype(p.dtype)
        if p.peer_compatible:
            pts = cmu_sphere_points(100, p.radius)
        else:
            pts = np.asarray(fibonacci_directions(p.num_points, self._dtype)) * p.radius
        self.points_np = pts
        self.num_points = len(pts)

    @staticmethod
    def default_params():
        return InspectionTaskParams()

    @property
    def points(self) -> jax.Array:
        return jnp.asarray(self.points_np, self._dtype)

    @property
    def observation_size(self) -> int:
        return 15 if self.weighted else 11

    @property
    def action_size(self) -> int:
        return 3

    @property
    def backend(self) -> str:
        return "jaxsat"

    #: uniforms per episode start: radius, two angles of the position, of the velocity, the
    #: Sun angle (weighted: three more for the priority vector, first)
    uniforms_per_episode = 7

    def start_from_uniform(self, u):
        """(deputy (6,), Sun angle ()) from 7 uniforms in [0, 1), in the peer's draw order
        (inspection_v0.py:295-308)."""
        p, dt = self.params, self._dtype
        u = jnp.asarray(u, dt)
        r = p.start_radius[0] + (p.start_radius[1] - p.start_radius[0]) * u[0]
        s = p.start_speed[0] + (p.start_speed[1] - p.start_speed[0]) * u[3]
        if p.peer_compatible:  # utils.py:8-28: (r sin t cos f, r sin t sin f, r cos t)
            pos = _peer_polar(r, 2 * jnp.pi * u[1], jnp.pi * (u[2] - 0.5))
            vel = _peer_polar(s, 2 * jnp.pi * u[4], jnp.pi * (u[5] - 0.5))
        else:
            pos = _isotropic(r, u[1], 2 * jnp.pi * u[2])
            vel = _isotropic(s, u[4], 2 * jnp.pi * u[5])
        return jnp.concatenate([pos, vel]).astype(dt), (2 * jnp.pi * u[6]).astype(dt)

    def reset(self, rng: jax.Array) -> State:
        k_start, k_loop = jax.random.split(rng)
        deputy, sun = self.start_from_uniform(jax.random.uniform(k_start, (7,), self._dtype))
        return self.reset_to(deputy, sun, k_loop)

    def reset_from_uniform(self, u: jax.Array, key: jax.Array) -> State:
        """Episode from ``start_from_uniform(u)`` (``FreshAutoResetWrapper``'s fresh
        episodes)."""
        return self.reset_to(*self.start_from_uniform(u), key)

    def reset_to(self, deputy, sun_angle, key) -> State:
        """Episode from a start [x, y, z, vx, vy, vz] (6,) m, m/s and the Sun angle () rad
        (validated when concrete: ``check_start``)."""
        return self._start(deputy, sun_angle, key, None)

    def _start(self, deputy, sun_angle, key, priority) -> State:
        if not isinstance(deputy, jax.core.Tracer) and not isinstance(sun_angle, jax.core.Tracer):
            self.params.check_start(deputy, sun_angle)
        p, dt = self.params, self._dtype
        ls = self.loop.init(jnp.asarray(deputy, dt)[None], key)
        pts = self.points
        priority = jnp.asarray([1.0, 0.0, 0.0] if priority is None else priority, dt)
        weights = point_weights(pts, priority)  # the Target weighs its points always
        sun = jnp.asarray(sun_angle, dt)
        cam = self.plant.true_state(ls.plant)[0, :3]
        seen = inspect(pts, cam, sun_position(sun), p.radius, p.fov)
        zero = jnp.zeros((), dt)
        kkey = jax.random.fold_in(key, 1)
        st = InspectionState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            inspected=seen,
            sun=sun,
            centers=jnp.zeros((KMAX, 3), dt),
            k=jnp.zeros((), jnp.int32),
            kkey=kkey,
            status=jnp.zeros((), jnp.int32),
            delta_v=zero,
            weights=weights,
            priority=priority,
        )
        st, obs = self._observe(st, cam)
        info = {
            "status": st.status,
            "time_limit": zero,
            "terminated": zero,
            "truncated": zero,
            "inspected": jnp.sum(seen).astype(jnp.int32),
            **{k: zero for k in self.reward_terms},
        }
        metrics = {k: zero for k in self.metric_names}
        return State(st, obs, zero, zero, metrics, info)

    def _observe(self, st: InspectionState, cam):
        """Runs the k-means step -> (state with its centers, observation)."""
        p, dt = self.params, self._dtype
        pts = self.points
        lit = illuminated(pts, sun_position(st.sun), p.radius)
        cand = ~st.inspected & lit & (st.weights != 0)
        kkey, sub = jax.random.split(st.kkey)
        centers, k = kmeans(pts, cand, st.centers, st.k, sub, p.kmeans_max_iter)
        u = nearest_direction(centers, k, jnp.sum(cand), cam)
        st = st.replace(centers=centers, k=k, kkey=kkey)
        rel = self.plant.true_state(st.plant)[0]
        sun = st.sun if p.peer_compatible else jnp.mod(st.sun, 2 * jnp.pi)
        count = jnp.sum(st.inspected).astype(dt)
        parts = [rel, sun[None], count[None], u]
        if self.weighted:
            parts += [st.priority, jnp.sum(st.weights * st.inspected)[None]]
        return st, jnp.concatenate([x.astype(dt) for x in parts])

    def step(self, state: State, action: jax.Array) -> State:
        p, dt = self.params, self._dtype
        st: InspectionState = state.pipeline_state
        u = jnp.clip(jnp.asarray(action, dt), -1.0, 1.0)
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        ls, si = self.loop.step(LoopState(st.plant, st.key, st.acc, st.held), u[None])
        prev, rel, thrust, t = si.true_prev[0], si.true[0], si.applied[0], si.t
        sun = st.sun + p.n * p.dt
        seen = st.inspected | inspect(self.points, rel[:3], sun_position(sun), p.radius, p.fov)
        count0, count = jnp.sum(st.inspected), jnp.sum(seen)
        w0, w1 = jnp.sum(st.weights * st.inspected), jnp.sum(st.weights * seen)
        d = jnp.linalg.norm(rel[:3])
        if p.peer_compatible:  # reward.py:134-162 with utils.py:69-86: the change of speed
            dv = jnp.abs(jnp.linalg.norm(rel[3:]) - jnp.linalg.norm(prev[3:]))
        else:
            dv = jnp.sum(jnp.abs(thrust)) / p.mass * p.dt
        crash = d < p.crash_radius
        oob = d > p.max_distance
        if self.weighted:
            done_pts = w1 >= p.weight_threshold
            success_r = jnp.where(done_pts, 1.0, 0.0)
            unsafe = free_drift_min_distance(rel, p.n) < p.crash_radius
            success_r = jnp.where(done_pts & unsafe, -1.0, success_r)
            gained = w1 - w0
        else:
            done_pts = count >= p.threshold
            hit = (count == p.threshold) if p.peer_compatible else done_pts
            success_r = jnp.where(hit, 1.0, 0.0)
            gained = (count - count0).astype(dt)
        if p.peer_compatible:
            timeout = t > p.max_time
            term, trunc = crash | done_pts, oob | timeout
        else:
            timeout = (t >= p.max_time - 1e-6 * p.dt) & ~(crash | done_pts | oob)
            term = crash | done_pts | oob
            trunc = timeout & ~term
        # status: later checks overwrite earlier ones (inspection_v0.py:376-392)
        status = jnp.where(done_pts, SUCCESS, st.status)
        status = jnp.where(crash, CRASH, status)
        status = jnp.where(timeout, TIMEOUT, status)
        status = jnp.where(oob, OUT_OF_BOUNDS, status).astype(jnp.int32)
        terms = {
            "observed_points": p.points_reward * gained,
            "delta_v": -p.delta_v_weight * dv,
            "success": success_r,
            "crash": -1.0 * crash,
            "out_of_bounds": jnp.zeros((), dt) if p.peer_compatible else -1.0 * oob,
        }
        reward = sum(terms[k] for k in self.reward_terms)
        st = st.replace(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            inspected=seen,
            sun=sun.astype(dt),
            status=status,
            delta_v=st.delta_v + (jnp.sum(jnp.abs(thrust)) / p.mass * p.dt).astype(dt),
        )
        st, obs = self._observe(st, rel[:3])
        info = dict(state.info)
        info.update({k: jnp.asarray(terms[k]).astype(dt) for k in self.reward_terms})
        info["status"] = status
        info["terminated"] = term.astype(dt)
        info["truncated"] = trunc.astype(dt)
        info["time_limit"] = (trunc & ~term).astype(dt)
        info["inspected"] = count.astype(jnp.int32)
        metrics = dict(state.metrics)
        metrics |= {
            "success": (done_pts & term).astype(dt),
            "crash": crash.astype(dt),
            "out_of_bounds": oob.astype(dt),
            "timeout": timeout.astype(dt),
            "inspected": (count - count0).astype(dt),
        }
        return state.replace(
            pipeline_state=st,
            obs=obs,
            reward=reward.astype(dt),
            done=(term | trunc).astype(dt),
            metrics=metrics,
            info=info,
        )

    # gymnasium adapter hooks (jaxsat.gym.TaskGymEnv) -----------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite (low, high) with a factor-2 margin: positions within max_distance plus one
        step, speeds up to the fastest start plus full thrust and the CW drift at max_distance
        over a whole episode; the Sun angle (peer-compatible: unwrapped over the episode),
        the count, unit vectors and the weight in their ranges."""
        p = self.params
        accel = math.sqrt(3.0) * p.f_c / p.mass + 3.0 * p.n**2 * p.max_distance
        v = 2.0 * (p.start_speed[1] + accel * (p.max_time + p.dt))
        r = 2.0 * (p.max_distance + v * p.dt)
        sun_hi = 2 * math.pi * (1 + (p.n * (p.max_time + 2 * p.dt) if p.peer_compatible else 0))
        low = [-r] * 3 + [-v] * 3 + [0.0, 0.0] + [-1.0] * 3
        high = [r] * 3 + [v] * 3 + [sun_hi, float(self.num_points)] + [1.0] * 3
        if self.weighted:
            low += [-1.0] * 3 + [0.0]
            high += [1.0] * 3 + [1.0]
        return np.array(low), np.array(high)

    def start_from_options(self, options) -> tuple:
        """reset(options={"deputy": [x, y, z, vx, vy, vz], "sun_angle": a}) (m, m/s, rad;
        weighted: optional "priority_vector" (3,)) -> reset_to's arguments before the key."""
        keys = {"deputy", "sun_angle"}
        allowed = keys | ({"priority_vector"} if self.weighted else set())
        if not isinstance(options, dict) or not keys <= set(options) <= allowed:
            got = sorted(options) if isinstance(options, dict) else options
            extra = ' (optional "priority_vector": (3,))' if self.weighted else ""
            raise ValueError(
                "reset options must be {'deputy': [x, y, z, vx, vy, vz], 'sun_angle': a} "
                f"(m, m/s, rad){extra}, got {got!r}"
            )
        s, a = self.params.check_start(options["deputy"], options["sun_angle"], "reset option")
        args = (s.astype(self.params.dtype), np.asarray(a, self.params.dtype))
        if not self.weighted:
            return args
        pv = options.get("priority_vector", [1.0, 0.0, 0.0])  # target.py: the Target's default
        pv = check_vector("reset option", "priority_vector", pv, (3,))
        if not np.linalg.norm(pv) > 0:
            raise ValueError("reset option.priority_vector must be nonzero")
        return args + ((pv / np.linalg.norm(pv)).astype(self.params.dtype),)

    def end_flags(self, state: State) -> tuple[bool, bool]:
        return bool(state.info["terminated"] > 0), bool(state.info["truncated"] > 0)

    def episode_info(self, state: State) -> dict[str, Any]:
        """Host-side info as the peer's (inspection_v0.py:327-328): ``reward_components``
        and ``status``, plus ``time_s``, ``inspected`` (points) and the thruster ``delta_v``."""
        st = state.pipeline_state
        return {
            "reward_components": {k: float(state.info[k]) for k in self.reward_terms},
            "status": STATUS_NAMES[int(state.info["status"])],
            "time_s": float(self.plant.elapsed(st.plant)),
            "inspected": int(np.sum(st.inspected)),
            "delta_v": float(st.delta_v),
        }

    def render_positions(self, state: State) -> tuple[np.ndarray, float]:
        """The deputy position (1, 3) m and the view's half-width, m."""
        rel = np.asarray(self.plant.true_state(state.pipeline_state.plant))
        return rel[:, :3], 1.2 * self.params.start_radius[1]


def _peer_polar(r, theta, phi):
    """safe_autonomy_sims/gym/inspection/utils.py:8-28: (r sin theta cos phi,
    r sin theta sin phi, r cos theta) -> (3,)."""
    return jnp.stack(
        [r * jnp.sin(theta) * jnp.cos(phi), r * jnp.sin(theta) * jnp.sin(phi), r * jnp.cos(theta)]
    )


class WeightedInspectionEnv(InspectionEnv):
    """brax Env of the weighted inspection task: the priority vector weights the points, the
    success needs the inspected weight >= weight_threshold and pays -1 instead of +1 when the
    free-drifting trajectory would come within crash_radius within an orbit
    (weighted_inspection_v0.py:137-160)."""

    weighted = True
    uniforms_per_episode = 10

    @staticmethod
    def default_params():
        return WeightedInspectionParams()

    def start_from_uniform(self, u):
        """(deputy, Sun angle, priority vector (3,)) from 10 uniforms: the priority vector's
        three U(-1, 1) first (weighted_inspection_v0.py:67-68), then as the base task."""
        u = jnp.asarray(u, self._dtype)
        pv = 2.0 * u[:3] - 1.0
        deputy, sun = super().start_from_uniform(u[3:])
        return deputy, sun, pv / jnp.linalg.norm(pv)

    def reset(self, rng: jax.Array) -> State:
        k_start, k_loop = jax.random.split(rng)
        u = jax.random.uniform(k_start, (10,), self._dtype)
        deputy, sun, pv = self.start_from_uniform(u)
        return self.reset_to(deputy, sun, pv, k_loop)

    def reset_to(self, deputy, sun_angle, priority, key) -> State:
        """Episode from a start (6,), the Sun angle () rad and the unit priority vector (3,)."""
        return self._start(deputy, sun_angle, key, priority)
