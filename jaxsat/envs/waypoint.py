"""Low-level point-to-point environment of the paper (SPEC section 4) as a brax Env.

Observation O = ((dr - dr_g) / 1000, dv)  (6,), float32
Action      u in [-1, 1]^3 (clipped), thrust = u * f_c  N per axis
Reward      alpha / (|e| + 1) + beta (|e_prev| - |e|) - nu |dv|_1 * 1{|dv| > v_lim}
            + success_bonus * 1{success} - step_cost - fuel_cost * dV,   e = dr - dr_g,
            v_lim = min(eta sigma |e|, speed_cap)
Termination success |e| < success_radius; out of bounds (any |dr_k| > position_bound);
            time >= max_time is a truncation (info['time_limit'] = 1), not a failure terminal;
            a non-finite action ends the episode with reward NaN (info['nonfinite_action']).

The success bonus, the step cost and the speed cap are additions to the paper's reward. Without
a bonus or cost a policy can hover just outside the success sphere forever (the parking trap,
SPEC section 4). Without a cap the speed limit eta sigma |e| grows with distance, and a policy
calibrated to the paper's mean episode time rides it to ~13 m/s on 600 m legs where the paper's
agent peaks near 7 m/s; speed_cap = inf restores the paper's reward exactly.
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

from jaxsat.constants import (
    DEPUTY_MASS,
    DT,
    F_C,
    MAX_HILL_RANGE,
    N_DEFAULT,
    OBS_POSITION_SCALE,
    POSITION_BOUND,
    WAYPOINT_TIMEOUT,
)
from jaxsat.loop import ClosedLoop, Controller, LoopState, policy_input
from jaxsat.plants.base import Plant
from jaxsat.plants.registry import make_plant
from jaxsat.tasks.accumulate import step_path_length
from jaxsat.validation import check_positive, check_vector

__all__ = ["WaypointParams", "WaypointEnv", "EnvState"]


@dataclasses.dataclass(frozen=True)
class WaypointParams:
    """Paper defaults for the training environment (SI units)."""

    n: float = N_DEFAULT  # chief mean motion, rad/s (500 km circular orbit)
    dt: float = DT  # policy step, s
    mass: float = DEPUTY_MASS  # deputy mass, kg
    f_c: float = F_C  # per-axis thrust bound, N
    alpha: float = 1e-3  # proximity reward weight
    beta: float = 1e-2  # progress reward weight, 1/m
    nu: float = 1e-2  # speed-penalty weight, s/m
    sigma: float = 0.308  # speed-limit slope, 1/s
    eta: float = 0.13  # speed-limit factor (not in the paper; calibrated, see docs/training.md)
    speed_cap: float = 8.0  # m/s, upper bound of the speed limit (addition; inf: the paper's)
    success_bonus: float = 0.1  # terminal reward on success (addition to the paper's reward)
    step_cost: float = 0.0  # per-step cost (alternative remedy for the parking trap)
    fuel_cost: float = 0.0  # s/m, weight of the step's delta-v |u|/m dt (addition; 0: none)
    success_radius: float = 10.0  # m (15 m in the LINCS experiments)
    max_time: float = WAYPOINT_TIMEOUT  # s, truncation
    position_bound: float = POSITION_BOUND  # m, out of bounds if any |dr_k| exceeds it
    start_scale: tuple[float, float, float] = (1.17, 2.5, 1.0)
    sample_half_width: float = 240.0  # m: x, y ~ U([-w, w]^3), dr = start_scale * x
    obs_position_scale: float = OBS_POSITION_SCALE  # m
    dtype: str = "float32"

    def __post_init__(self):
        o = "WaypointParams"
        for f in ("n", "dt", "mass", "f_c", "sigma", "success_radius", "max_time"):
            check_positive(o, f, getattr(self, f))
        for f in ("alpha", "beta", "nu", "eta", "success_bonus", "step_cost", "fuel_cost"):
            check_positive(o, f, getattr(self, f), allow_zero=True)
        cap = self.speed_cap
        if isinstance(cap, bool) or not (isinstance(cap, (int, float)) and cap > 0):
            raise ValueError(f"{o}.speed_cap must be a number in (0, inf], got {self.speed_cap!r}")
        check_positive(o, "sample_half_width", self.sample_half_width)
        check_positive(o, "obs_position_scale", self.obs_position_scale)
        scale = check_vector(o, "start_scale", self.start_scale, (3,))
        if not (scale > 0).all():
            raise ValueError(f"{o}.start_scale entries must be > 0, got {self.start_scale!r}")
        check_positive(o, "position_bound", self.position_bound, hi=MAX_HILL_RANGE)
        reach = float(scale.max()) * self.sample_half_width
        if self.position_bound <= reach:
            raise ValueError(
                f"{o}.position_bound must exceed the sampled extent "
                f"max(start_scale) * sample_half_width = {reach:g} m (the bounds would be "
                f"inverted), got {self.position_bound!r}"
            )
        if self.success_radius >= 2 * reach:
            raise ValueError(
                f"{o}.success_radius must be < {2 * reach:g} m (the largest start-goal distance),"
                f" got {self.success_radius!r}"
            )
        if self.max_time < self.dt:
            raise ValueError(f"{o}.max_time must be >= dt = {self.dt}, got {self.max_time!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"{o}.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    def check_task(self, start, goal, shape=(3,), owner="WaypointEnv.reset_to"):
        """An explicit episode's start and goal (m), validated: real, finite, of `shape` and
        inside the episode's box |x|, |y|, |z| <= position_bound (a start outside it ends the
        episode at once; observations stay inside the gym adapters' observation_space).
        Returns them as float64 arrays; ValueError names the argument and the range."""
        b = self.position_bound
        out = []
        for name, v in (("start", start), ("goal", goal)):
            out.append(check_vector(owner, name, v, shape, bound=b))
        return out[0], out[1]

    @property
    def max_steps(self) -> int:
        """Episode length in policy steps."""
        return int(math.ceil(self.max_time / self.dt - 1e-9))


@struct.dataclass
class EnvState:
    """Physical state (brax pipeline_state): plant state, goal and per-episode accumulators."""

    plant: object  # the plant's state pytree
    goal: jax.Array  # (3,) goal position, Hill frame, m
    key: jax.Array  # key of the next plant step
    acc: jax.Array  # (1, 3) measured acceleration over the last step, m/s^2
    t: jax.Array  # elapsed s on the plant's clock
    distance: jax.Array  # path length so far, m
    delta_v: jax.Array  # sum |u|/m dt so far, m/s
    peak_speed: jax.Array  # max |dv| so far, m/s
    straight: jax.Array  # straight-line start-goal distance, m
    success: jax.Array  # 1.0 once the goal is reached
    held: Any = None  # (A, 3) thrust applied last step (the latency-aware filter's input)


class WaypointEnv(Env):
    """brax Env of SPEC section 4 over any single-agent plant (CW by default).

    Reward and termination on top of the closed-loop step (``jaxsat.loop.ClosedLoop``): the
    env's time is the plant's clock, a stochastic plant gets a fresh key every step.
    """

    def __init__(self, params: WaypointParams | None = None, plant: Plant | None = None):
        self.params = params = params if params is not None else WaypointParams()
        if plant is None:  # the registry's "cw" preset at the env's constants
            over = {"n": params.n, "dt": params.dt, "mass": params.mass, "dtype": params.dtype}
            plant = make_plant("cw", overrides=over)
        for f in ("dt", "mass"):
            if not math.isclose(getattr(plant, f), getattr(params, f), rel_tol=1e-12):
                raise ValueError(
                    f"WaypointEnv: plant.{f} = {getattr(plant, f)} differs from params.{f} = "
                    f"{getattr(params, f)}"
                )
        self.plant = plant
        self.loop = ClosedLoop(
            plant,
            controller=Controller(f_c=params.f_c, obs_position_scale=params.obs_position_scale),
        )
        self._dtype = jnp.dtype(params.dtype)

    # An env is a static argument of the programs that roll it out (``jaxsat.rollout``): equal
    # (and one program) when it is of the same class with equal attributes (params, plant,
    # filter, ...: every attribute a subclass sets counts), not only when it is the same object.
    def __eq__(self, other) -> bool:
        return type(other) is type(self) and vars(other) == vars(self)

    def __hash__(self) -> int:
        return hash((type(self), tuple(sorted(vars(self).items()))))

    # brax Env interface -------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return 6

    @property
    def action_size(self) -> int:
        return 3

    @property
    def backend(self) -> str:
        return "jaxsat"

    def sample_task(self, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Start and goal positions (3,), (3,) drawn as SPEC section 4."""
        return self.task_from_uniform(jax.random.uniform(rng, (6,), self._dtype))

    def task_from_uniform(self, u: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Start and goal (3,), (3,) from 6 uniforms in [0, 1): dr = scale * U(-w, w)^3."""
        p = self.params
        scale = jnp.asarray(p.start_scale, self._dtype)
        xy = (2.0 * jnp.asarray(u, self._dtype).reshape(2, 3) - 1.0) * p.sample_half_width
        return scale * xy[0], scale * xy[1]

    def reset(self, rng: jax.Array) -> State:
        k_task, k_plant = jax.random.split(rng)
        start, goal = self.sample_task(k_task)
        return self.reset_to(start, goal, k_plant)

    #: uniforms ``reset_from_uniform`` takes (``FreshAutoResetWrapper``'s fresh episodes)
    uniforms_per_episode = 6

    def reset_from_uniform(self, u: jax.Array, key: jax.Array) -> State:
        """Episode of ``task_from_uniform(u)`` (u (6,) in [0, 1))."""
        return self.reset_to(*self.task_from_uniform(u), key)

    def reset_to(self, start: jax.Array, goal: jax.Array, key: jax.Array) -> State:
        """Episode from a given start position (velocity 0) and goal, both (3,) m.

        Concrete inputs are validated (``WaypointParams.check_task``: finite, inside the
        position bound); under jit/vmap the caller validates (the gym adapters do)."""
        if not any(isinstance(x, jax.core.Tracer) for x in (start, goal)):
            self.params.check_task(start, goal)
        dt = self._dtype
        start = jnp.asarray(start, dt)
        goal = jnp.asarray(goal, dt)
        rel0, key = self._initial_states(start, goal, key)
        ls = self.loop.init(rel0, key)
        pstate = ls.plant
        zero = jnp.zeros((), dt)
        es = EnvState(
            plant=pstate,
            goal=goal,
            key=ls.key,
            acc=ls.acc,
            t=zero,
            distance=zero,
            delta_v=zero,
            peak_speed=zero,
            straight=jnp.linalg.norm(start - goal),
            success=zero,
            held=ls.held,
        )
        obs = self._obs(self.plant.observe(pstate)[0], goal)
        info = {"time_limit": zero, "out_of_bounds": zero, "nonfinite_action": zero}
        metrics = {"success": zero, **{k: zero for k in self.metric_names}}
        return State(es, obs, zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        p, dt = self.params, self._dtype
        es: EnvState = state.pipeline_state
        if jnp.shape(action) != (3,):
            raise ValueError(
                f"{type(self).__name__}.step: action must have shape (3,) (thrust per axis in "
                f"[-1, 1]), got shape {jnp.shape(action)}"
            )
        u = jnp.clip(jnp.asarray(action, dt), -1.0, 1.0)
        # A non-finite action is not hidden: zero thrust is applied (the plant stays
        # finite), the episode ends, info['nonfinite_action'] = 1 and the reward is NaN.
        bad_action = ~jnp.all(jnp.isfinite(u))
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        actions = self._actions(es, u)
        ls, si = self.loop.step(LoopState(es.plant, es.key, es.acc, es.held), actions)
        prev, rel = si.true_prev[0].astype(dt), si.true[0].astype(dt)  # a float64 plant
        t = si.t.astype(dt)

        err_prev = jnp.linalg.norm(prev[:3] - es.goal)
        err = jnp.linalg.norm(rel[:3] - es.goal)
        speed = jnp.linalg.norm(rel[3:])
        fast = speed > jnp.minimum(p.eta * p.sigma * err, p.speed_cap)
        success = err < p.success_radius
        oob = jnp.any(jnp.abs(rel[:3]) > p.position_bound)
        timeout = (t >= p.max_time - 1e-6 * p.dt) & ~success & ~oob
        reward = (
            p.alpha / (err + 1.0)
            + p.beta * (err_prev - err)
            - p.nu * jnp.sum(jnp.abs(rel[3:])) * fast
            + p.success_bonus * success
            - p.step_cost
            - p.fuel_cost * si.delta_v[0].astype(dt)
            - self._penalty(si)
        )
        reward = jnp.where(bad_action, jnp.nan, reward)
        done = success | oob | timeout | bad_action
        es = EnvState(
            plant=ls.plant,
            goal=es.goal,
            key=ls.key,
            acc=ls.acc,
            t=t,
            distance=es.distance + step_path_length(si)[0].astype(dt),
            delta_v=es.delta_v + si.delta_v[0].astype(dt),
            peak_speed=jnp.maximum(es.peak_speed, speed),
            straight=es.straight,
            success=success.astype(dt),
            held=ls.held,
        )
        obs = self._obs(si.meas[0], es.goal)
        info = dict(state.info)
        info["time_limit"] = timeout.astype(dt)
        info["out_of_bounds"] = oob.astype(dt)
        info["nonfinite_action"] = bad_action.astype(dt)
        metrics = dict(state.metrics)
        metrics["success"] = success.astype(dt)
        metrics.update(self._step_metrics(si))
        return state.replace(
            pipeline_state=es,
            obs=obs,
            reward=reward.astype(dt),
            done=done.astype(dt),
            metrics=metrics,
            info=info,
        )

    # hooks (jaxsat.envs.safe.SafeWaypointEnv adds moving obstacles and the RTA filter) --------
    def _initial_states(self, start, goal, key):
        """Hill states (A, 6) of every deputy at reset (deputy 0: the trainee, at rest at
        start) and the key left for the loop."""
        del goal
        return jnp.concatenate([start, jnp.zeros(3, start.dtype)])[None], key

    def _actions(self, es: EnvState, u: jax.Array) -> jax.Array:
        """Actions (A, 3) of every deputy for the trainee's clipped action u (3,)."""
        del es
        return u[None]

    def _penalty(self, si) -> jax.Array:
        """Reward subtracted for the step (StepInfo si): none here."""
        return jnp.zeros((), self._dtype)

    #: names of the extra per-step metrics ``_step_metrics`` returns (brax sums them per episode)
    metric_names: tuple[str, ...] = ()

    def _step_metrics(self, si) -> dict:
        """Extra per-step metrics (keys: ``metric_names``): none here."""
        return {}

    # gymnasium adapter hooks (jaxsat.gym.TaskGymEnv) -----------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite (low, high) (6,) with a factor-2 margin: speed <= sqrt(3) f_c / m * max_time
        (full thrust for a whole episode); |dr - dr_g| <= position bound + one step at that
        speed + the goal extent, over obs_position_scale."""
        p = self.params
        v = 2.0 * np.sqrt(3.0) * p.f_c / p.mass * p.max_time
        reach = max(p.start_scale) * p.sample_half_width
        r = 2.0 * (p.position_bound + v * p.dt + reach) / p.obs_position_scale
        hi = np.array([r, r, r, v, v, v])
        return -hi, hi

    def start_from_options(self, options) -> tuple[np.ndarray, np.ndarray]:
        """reset(options={"start": (3,), "goal": (3,)}) (m) -> reset_to's (start, goal) in the
        env's dtype, validated (``WaypointParams.check_task``)."""
        if not isinstance(options, dict) or set(options) != {"start", "goal"}:
            got = sorted(options) if isinstance(options, dict) else options
            raise ValueError(
                f"reset options must be {{'start': (3,), 'goal': (3,)}} in m, got {got!r}"
            )
        start, goal = self.params.check_task(
            options["start"], options["goal"], owner="reset option"
        )
        return start.astype(self.params.dtype), goal.astype(self.params.dtype)

    def end_flags(self, state: State) -> tuple[bool, bool]:
        """(terminated, truncated) of a host-side state: the time limit truncates."""
        trunc = bool(state.info["time_limit"] > 0)
        return bool(state.done > 0) and not trunc, trunc

    def episode_info(self, state: State) -> dict[str, Any]:
        """Host-side info of a state: success, out of bounds, time, path length, delta-v."""
        es = state.pipeline_state
        return {
            "success": bool(state.metrics["success"] > 0),
            "out_of_bounds": bool(state.info["out_of_bounds"] > 0),
            "time_s": float(es.t),
            "distance_m": float(es.distance),
            "delta_v": float(es.delta_v),
        }

    def render_positions(self, state: State) -> tuple[np.ndarray, float]:
        """Deputy positions (A, 3) m to draw and the half-width of the view, m."""
        rel = np.asarray(self.plant.true_state(state.pipeline_state.plant))
        p = self.params
        return rel[:, :3], 1.1 * max(p.start_scale) * p.sample_half_width

    # helpers ---------------------------------------------------------------------------------
    def _obs(self, meas: jax.Array, goal: jax.Array) -> jax.Array:
        """((dr - dr_g) / obs_position_scale, dv) -> (6,)."""
        return policy_input(meas, goal, self.params.obs_position_scale, self._dtype)
