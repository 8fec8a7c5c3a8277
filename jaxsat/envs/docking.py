"""3D docking (safe-autonomy-sims 4.2.3 ``Docking-v0``) as a brax Env on the closed loop.

One deputy (m = 12 kg, +-1 N per Hill axis, 1 s steps) docks on the chief at the Hill origin
under the CW dynamics (n = 0.001027 rad/s), stepped by ``jaxsat.loop.ClosedLoop`` over the
exact zero-order-hold CW plant (``jaxsat.plants.cw.CWPlant``).

Observation [x, y, z, vx, vy, vz, |v|, v_lim]  (8,), m and m/s, the env's dtype
Action      u in [-1, 1]^3 (clipped; non-finite -> 0), thrust = u * f_c N per axis
v_lim       v_max + a n (d - r_vlim) = 0.2 + 2 n (d - 0.5) m/s, d = |r| m
Reward      c (exp(-k d) - exp(-k d_prev)), k = ln(pivot_ratio) / pivot    (distance pivot)
            - (delta_v_weight * dV + delta_v_bias)                           (delta-v)
            - max(|v| - v_lim, 0)                                           (speed limit)
            + (1 + (1 - t / max_time)) on docking                           (success)
            - 1 on a crash, out of bounds or the time limit                  (failure)
End         docked: d < docking_radius and |v| < v_lim; crash: d < docking_radius otherwise;
            out of bounds: d > max_distance; velocity violation: the summed speed-limit
            excess > max_v_violation; time limit: t >= max_time.
Status      info["status"]: 0 running, 1 success, 2 crash, 3 out of bounds, 4 timeout,
            5 max velocity violation (``STATUS_NAMES``).

``DockingParams(peer_compatible=True)`` reproduces the peer step for step (in float64; its
file:line in docs/tasks.md): starts on the z >= 0 half-sphere only (its polar_to_cartesian gives
z = r cos(phi) with phi ~ U(-pi/2, pi/2)), dV is the change of speed ||v| - |v_prev|| weighted
1/m, the time limit is t > max_time (2001 steps), and out of bounds and the velocity
violation are truncations. The default corrects these: starts isotropic on the full sphere,
dV = sum_k |F_k| dt / m (the thrusters' delta-v), 2000 steps, and every failure is a
termination (``info["truncated"]`` and ``info["time_limit"]`` only at the time limit). The
dynamics is the exact CW step in both (the peer integrates with RK45: 1e-11 m apart over 200
steps, measured in docs/tasks.md).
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

from jaxsat.loop import ClosedLoop, Controller, LoopState
from jaxsat.plants.cw import CWPlant
from jaxsat.validation import check_bool, check_positive, check_vector

__all__ = [
    "DockingParams",
    "DockingEnv",
    "DockingState",
    "STATUS_NAMES",
    "peer_polar_to_cartesian",
    "speed_limit",
    "docking_terms",
    "end_split",
    "status_code",
]

#: info["status"] codes, the peer's status strings (docking_v0.py:168-170); "Collision"
#: (deputy-deputy) only in multi-deputy docking (``jaxsat.envs.multidocking``)
STATUS_NAMES = (
    "Running",
    "Success",
    "Crash",
    "Out of Bounds",
    "Timeout",
    "Max Velocity Violation",
    "Collision",
)
RUNNING, SUCCESS, CRASH, OUT_OF_BOUNDS, TIMEOUT, VELOCITY = range(6)


def _check_interval(o: str, name: str, v) -> None:
    if not (
        isinstance(v, tuple)
        and len(v) == 2
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        and all(math.isfinite(x) for x in v)
        and 0 <= v[0] <= v[1]
    ):
        raise ValueError(f"{o}.{name} must be a (low, high) pair with 0 <= low <= high, got {v!r}")


@dataclasses.dataclass(frozen=True)
class DockingParams:
    """The peer's docking defaults (safe-autonomy-sims 4.2.3 / safe-autonomy-simulation 2.2.1;
    file:line in docs/tasks.md), SI units."""

    n: float = 0.001027  # chief mean motion, rad/s
    mass: float = 12.0  # deputy mass, kg
    f_c: float = 1.0  # per-axis thrust bound, N
    dt: float = 1.0  # step, s
    docking_radius: float = 0.2  # m
    max_time: float = 2000.0  # s
    max_distance: float = 10000.0  # m
    max_v_violation: float = 5.0  # m/s, summed speed-limit excess that ends an episode
    v_max: float = 0.2  # m/s, speed limit at d = r_vlim
    v_slope: float = 2.0  # speed-limit slope, in units of n
    r_vlim: float = 0.5  # m, distance of v_max in the speed limit
    pivot_c: float = 2.0  # distance-pivot scale
    pivot_ratio: float = 2.0
    pivot: float = 100.0  # m
    delta_v_bias: float = 0.0
    start_radius: tuple[float, float] = (100.0, 150.0)  # m, r ~ U
    start_speed: tuple[float, float] = (0.0, 0.8)  # m/s, |v| ~ U
    peer_compatible: bool = False
    dtype: str = "float32"

    def __post_init__(self):
        o = "DockingParams"
        for f in ("n", "mass", "f_c", "dt", "docking_radius", "max_time", "max_distance"):
            check_positive(o, f, getattr(self, f))
        for f in ("max_v_violation", "v_max", "pivot_c", "pivot"):
            check_positive(o, f, getattr(self, f))
        for f in ("v_slope", "r_vlim"):
            check_positive(o, f, getattr(self, f), allow_zero=True)
        if not (
            isinstance(self.pivot_ratio, (int, float))
            and math.isfinite(self.pivot_ratio)
            and self.pivot_ratio > 1
        ):
            raise ValueError(
                f"{o}.pivot_ratio must be a finite number > 1, got {self.pivot_ratio!r}"
            )
        if not (isinstance(self.delta_v_bias, (int, float)) and math.isfinite(self.delta_v_bias)):
            raise ValueError(f"{o}.delta_v_bias must be a finite number, got {self.delta_v_bias!r}")
        _check_interval(o, "start_radius", self.start_radius)
        _check_interval(o, "start_speed", self.start_speed)
        if not self.start_radius[0] > self.docking_radius:
            raise ValueError(
                f"{o}.start_radius must start above docking_radius = {self.docking_radius}, "
                f"got {self.start_radius!r}"
            )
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
    def delta_v_weight(self) -> float:
        """Weight of dV in the reward: the peer's 1/m on its change of speed
        (reward.py:56-84); 0.01 s/m on the thrusters' delta-v (the peer's CoRL docking task,
        configs/docking/agent.yml:309-317)."""
        return 1.0 / self.mass if self.peer_compatible else 0.01

    @property
    def max_steps(self) -> int:
        """Longest episode in steps (the peer's: one more, t > max_time)."""
        k = int(math.ceil(self.max_time / self.dt - 1e-9))
        return k + 1 if self.peer_compatible else k

    def check_deputy(self, deputy, owner: str = "DockingEnv.reset_to") -> np.ndarray:
        """A start [x, y, z, vx, vy, vz] (m, m/s) validated: finite, of shape (6,), inside
        max_distance -> float64 array; ValueError names the argument and the range."""
        s = check_vector(owner, "deputy", deputy, (6,))
        if not np.linalg.norm(s[:3]) <= self.max_distance:
            raise ValueError(
                f"{owner}.deputy position must lie within max_distance = {self.max_distance:g} m"
                f" of the chief, got |r| = {np.linalg.norm(s[:3]):g} m"
            )
        return s


def peer_polar_to_cartesian(r, theta, phi):
    """The peer's polar_to_cartesian (gym/docking/utils.py:6-26): (r sin phi cos theta,
    r sin phi sin theta, r cos phi) -> (..., 3); with phi in [-pi/2, pi/2], z >= 0."""
    return jnp.stack(
        [r * jnp.sin(phi) * jnp.cos(theta), r * jnp.sin(phi) * jnp.sin(theta), r * jnp.cos(phi)],
        axis=-1,
    )


def _isotropic(r, u_cos, theta):
    """r times a direction uniform on the sphere (cos of the polar angle 1 - 2 u_cos)."""
    c = 1.0 - 2.0 * u_cos
    s = jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0))
    return jnp.stack([r * s * jnp.cos(theta), r * s * jnp.sin(theta), r * c], axis=-1)


def speed_limit(p: DockingParams, d):
    """v_lim = v_max + v_slope n (d - r_vlim) m/s at distance d m (utils.py:87-124)."""
    return p.v_max + p.v_slope * p.n * (d - p.r_vlim)


def docking_terms(p: DockingParams, prev, rel, thrust, t, violation):
    """One step's reward terms and end flags from the Hill states before/after prev, rel
    (..., 6) m, m/s, the applied thrust (..., 3) N, the clock after the step t s and the summed
    speed-limit excess before it (...) m/s -> (terms dict, flags dict, new violation)."""
    d_prev = jnp.linalg.norm(prev[..., :3], axis=-1)
    d = jnp.linalg.norm(rel[..., :3], axis=-1)
    v = jnp.linalg.norm(rel[..., 3:], axis=-1)
    v_lim = speed_limit(p, d)
    k = math.log(p.pivot_ratio) / p.pivot
    if p.peer_compatible:  # utils.py:67-84: the change of speed
        dv = jnp.abs(v - jnp.linalg.norm(prev[..., 3:], axis=-1))
    else:  # the thrusters' delta-v
        dv = jnp.sum(jnp.abs(thrust), axis=-1) / p.mass * p.dt
    excess = jnp.maximum(v - v_lim, 0.0)
    violation = violation + excess
    in_dock = d < p.docking_radius
    safe = v < v_lim
    docked, crash = in_dock & safe, in_dock & ~safe
    oob = d > p.max_distance
    over = violation > p.max_v_violation
    if p.peer_compatible:
        timeout = t > p.max_time
    else:
        timeout = (t >= p.max_time - 1e-6 * p.dt) & ~(docked | crash | oob | over)
    terms = {
        "distance_pivot": p.pivot_c * (jnp.exp(-k * d) - jnp.exp(-k * d_prev)),
        "delta_v": -(p.delta_v_weight * dv + p.delta_v_bias),
        "velocity_constraint": -excess,
        "success": jnp.where(docked, 1.0 + (1.0 - t / p.max_time), 0.0),
        "timeout": -1.0 * timeout,
        "crash": -1.0 * crash,
        "out_of_bounds": -1.0 * oob,
    }
    flags = {"docked": docked, "crash": crash, "oob": oob, "over": over, "timeout": timeout}
    return terms, flags, violation


def end_split(p: DockingParams, f):
    """(terminated, truncated) from docking_terms' flags: the peer's split (docking_v0.py:
    330-366) in peer-compatible mode, else every failure terminates and only the time limit
    truncates."""
    if p.peer_compatible:
        return f["docked"] | f["crash"], f["oob"] | f["timeout"] | f["over"]
    term = f["docked"] | f["crash"] | f["oob"] | f["over"]
    return term, f["timeout"] & ~term


def status_code(f, prev):
    """The peer's status (docking_v0.py:345-364: later checks overwrite earlier ones):
    out of bounds > timeout > velocity violation > crash > success > prev."""
    s = jnp.where(f["docked"], SUCCESS, prev)
    s = jnp.where(f["crash"], CRASH, s)
    s = jnp.where(f["over"], VELOCITY, s)
    s = jnp.where(f["timeout"], TIMEOUT, s)
    return jnp.where(f["oob"], OUT_OF_BOUNDS, s).astype(jnp.int32)


@struct.dataclass
class DockingState:
    """brax pipeline_state: the plant state, the loop's key, measured acceleration (1, 3) and
    held thrust (1, 3), the summed speed-limit excess () m/s, the status code () and the
    episode's delta-v () m/s (sum_k |F_k| dt / m)."""

    plant: Any
    key: jax.Array
    acc: jax.Array
    held: Any
    violation: jax.Array
    status: jax.Array
    delta_v: jax.Array


class DockingEnv(Env):
    """brax Env of the docking task (module docstring); reset/step pure, jit/vmap as usual."""

    def __init__(self, params: DockingParams | None = None):
        self.params = p = params if params is not None else DockingParams()
        self.plant = CWPlant(n=p.n, dt=p.dt, mass=p.mass, dtype=p.dtype, increment=True)
        self.loop = ClosedLoop(self.plant, controller=Controller(f_c=p.f_c))
        self._dtype = jnp.dtype(p.dtype)

    @property
    def observation_size(self) -> int:
        return 8

    @property
    def action_size(self) -> int:
        return 3

    @property
    def backend(self) -> str:
        return "jaxsat"

    def start_from_uniform(self, u: jax.Array) -> jax.Array:
        """A start [x, y, z, vx, vy, vz] (6,) from 6 uniforms in [0, 1): radius, polar and
        azimuth angle of the position, then of the velocity (the peer's order,
        docking_v0.py:246-257)."""
        p, dt = self.params, self._dtype
        u = jnp.asarray(u, dt)
        r = p.start_radius[0] + (p.start_radius[1] - p.start_radius[0]) * u[0]
        s = p.start_speed[0] + (p.start_speed[1] - p.start_speed[0]) * u[3]
        if p.peer_compatible:
            pos = peer_polar_to_cartesian(r, 2 * jnp.pi * u[2], jnp.pi * (u[1] - 0.5))
            vel = peer_polar_to_cartesian(s, 2 * jnp.pi * u[5], jnp.pi * (u[4] - 0.5))
        else:
            pos = _isotropic(r, u[1], 2 * jnp.pi * u[2])
            vel = _isotropic(s, u[4], 2 * jnp.pi * u[5])
        return jnp.concatenate([pos, vel]).astype(dt)

    def reset(self, rng: jax.Array) -> State:
        k_start, k_loop = jax.random.split(rng)
        return self.reset_to(
            self.start_from_uniform(jax.random.uniform(k_start, (6,), self._dtype)), k_loop
        )

    #: uniforms ``reset_from_uniform`` takes (``FreshAutoResetWrapper``'s fresh episodes)
    uniforms_per_episode = 6

    def reset_from_uniform(self, u: jax.Array, key: jax.Array) -> State:
        """Episode from ``start_from_uniform(u)`` (u (6,) in [0, 1))."""
        return self.reset_to(self.start_from_uniform(u), key)

    def reset_to(self, deputy: jax.Array, key: jax.Array) -> State:
        """Episode from a given start [x, y, z, vx, vy, vz] (6,) m, m/s (validated when
        concrete: ``DockingParams.check_deputy``)."""
        if not isinstance(deputy, jax.core.Tracer):
            self.params.check_deputy(deputy)
        dt = self._dtype
        ls = self.loop.init(jnp.asarray(deputy, dt)[None], key)
        zero = jnp.zeros((), dt)
        ds = DockingState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            violation=zero,
            status=jnp.zeros((), jnp.int32),
            delta_v=zero,
        )
        obs = self._obs(self.plant.true_state(ls.plant)[0])
        info = {
            "status": ds.status,
            "time_limit": zero,
            "terminated": zero,
            "truncated": zero,
            **{k: zero for k in self.reward_terms},
        }
        metrics = {k: zero for k in self.metric_names}
        return State(ds, obs, zero, zero, metrics, info)

    #: the reward's terms, each in info every step (the peer's reward_components)
    reward_terms = (
        "distance_pivot",
        "delta_v",
        "velocity_constraint",
        "success",
        "timeout",
        "crash",
        "out_of_bounds",
    )
    #: per-step 0/1 metrics (brax sums them per episode)
    metric_names = ("success", "crash", "out_of_bounds", "timeout", "velocity_violation")

    def step(self, state: State, action: jax.Array) -> State:
        p, dt = self.params, self._dtype
        ds: DockingState = state.pipeline_state
        u = jnp.clip(jnp.asarray(action, dt), -1.0, 1.0)
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        ls, si = self.loop.step(LoopState(ds.plant, ds.key, ds.acc, ds.held), u[None])
        prev, rel, thrust = si.true_prev[0], si.true[0], si.applied[0]
        terms, f, violation = docking_terms(p, prev, rel, thrust, si.t, ds.violation)
        term, trunc = end_split(p, f)
        status = status_code(f, ds.status)
        reward = sum(terms[k] for k in self.reward_terms)
        ds = DockingState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            violation=violation.astype(dt),
            status=status,
            delta_v=ds.delta_v + (jnp.sum(jnp.abs(thrust)) / p.mass * p.dt).astype(dt),
        )
        info = dict(state.info)
        info.update({k: terms[k].astype(dt) for k in self.reward_terms})
        info["status"] = status
        info["terminated"] = term.astype(dt)
        info["truncated"] = trunc.astype(dt)
        info["time_limit"] = (trunc & ~term).astype(dt)  # brax bootstraps here
        metrics = dict(state.metrics)  # keeps what wrappers added (brax: "reward")
        metrics |= {
            "success": f["docked"].astype(dt),
            "crash": f["crash"].astype(dt),
            "out_of_bounds": f["oob"].astype(dt),
            "timeout": f["timeout"].astype(dt),
            "velocity_violation": f["over"].astype(dt),
        }
        return state.replace(
            pipeline_state=ds,
            obs=self._obs(rel),
            reward=reward.astype(dt),
            done=(term | trunc).astype(dt),
            metrics=metrics,
            info=info,
        )

    def _obs(self, rel: jax.Array) -> jax.Array:
        """[x, y, z, vx, vy, vz, |v|, v_lim] (8,) from the Hill state rel (6,)."""
        d = jnp.linalg.norm(rel[:3])
        v = jnp.linalg.norm(rel[3:])
        return jnp.concatenate([rel, jnp.stack([v, speed_limit(self.params, d)])]).astype(
            self._dtype
        )

    # gymnasium adapter hooks (jaxsat.gym.TaskGymEnv) -----------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite (low, high) (8,) with a factor-2 margin: |v| <= the fastest start plus full
        thrust on every axis and the CW drift at max_distance for a whole episode; positions
        within max_distance plus one step at that speed."""
        p = self.params
        accel = math.sqrt(3.0) * p.f_c / p.mass + 3.0 * p.n**2 * p.max_distance
        v = 2.0 * (p.start_speed[1] + accel * (p.max_time + p.dt))
        r = 2.0 * (p.max_distance + v * p.dt)
        lim = p.v_max + p.v_slope * p.n * (math.sqrt(3.0) * r + p.r_vlim)
        low = np.array([-r] * 3 + [-v] * 3 + [0.0, p.v_max - p.v_slope * p.n * p.r_vlim])
        high = np.array([r] * 3 + [v] * 3 + [math.sqrt(3.0) * v, lim])
        return low, high

    def start_from_options(self, options) -> tuple[np.ndarray]:
        """reset(options={"deputy": [x, y, z, vx, vy, vz]}) (m, m/s) -> reset_to's (deputy,)
        (6,) in the env's dtype, validated (``DockingParams.check_deputy``)."""
        if not isinstance(options, dict) or set(options) != {"deputy"}:
            got = sorted(options) if isinstance(options, dict) else options
            raise ValueError(
                f"reset options must be {{'deputy': [x, y, z, vx, vy, vz]}} (m, m/s), got {got!r}"
            )
        deputy = self.params.check_deputy(options["deputy"], "reset option")
        return (deputy.astype(self.params.dtype),)

    def end_flags(self, state: State) -> tuple[bool, bool]:
        """(terminated, truncated) of a host-side state (both at once in peer-compatible
        mode when a failure ends the episode at a docking-radius crash)."""
        return bool(state.info["terminated"] > 0), bool(state.info["truncated"] > 0)

    def episode_info(self, state: State) -> dict[str, Any]:
        """Host-side info of a state, laid out as the peer's (docking_v0.py:272-273): the last
        step's ``reward_components`` and the ``status`` name, plus the time ``time_s`` and the
        episode's thruster ``delta_v`` (m/s) so far."""
        ds = state.pipeline_state
        return {
            "reward_components": {k: float(state.info[k]) for k in self.reward_terms},
            "status": STATUS_NAMES[int(state.info["status"])],
            "time_s": float(self.plant.elapsed(ds.plant)),
            "delta_v": float(ds.delta_v),
        }

    def render_positions(self, state: State) -> tuple[np.ndarray, float]:
        """Deputy positions (A, 3) m to draw and the half-width of the view, m."""
        rel = np.asarray(self.plant.true_state(state.pipeline_state.plant))
        return rel[:, :3], 1.2 * self.params.start_radius[1]
