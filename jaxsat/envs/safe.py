"""Safe training env: the RTA filter inside the environment, other deputies as moving obstacles.

``SafeWaypointEnv`` is ``WaypointEnv`` (same observation, reward, termination, plant) with
two additions on the same closed loop (``jaxsat.loop.ClosedLoop(plant, rta=filter)``):

- the RTA filter between the policy and the plant: the policy proposes u (its action, whose
  log-probability PPO trains), the filter executes u_f (what the plant receives, what the
  state, the reward and delta-v follow). The reward subtracts an intervention penalty
  ``penalty * |u_f - u| / f_c`` (|.| the Euclidean norm of the thrust difference, N);
- ``ObstacleParams.count`` other deputies on random crossing paths: each episode picks, per
  obstacle, a point c on the trainee's start-goal line (a fraction U(cross) of the way), the
  time t_c the trainee would reach it at ``v_ref`` (+- U(time_jitter)), a direction d uniform
  on the sphere and a speed v_o ~ U(speed); the obstacle starts at c - d v_o t_c with velocity
  d v_o and thrusts only against the CW drift (-m f(x), clipped), so it crosses near c around
  t_c. Obstacles are deputies of the plant: the filter treats them as the experiments do
  (every deputy filtered against every other and the chief), so they yield too. The trainee
  does not observe them (its observation stays the 6 numbers of SPEC section 4): it learns to
  fly so that the filter needs to intervene less, not to see them.

The chief is always an obstacle (Hill origin). Per-step metrics ``rta_active`` and
``rta_intervention`` (the trainee's) are summed per episode by brax (``eval/episode_...``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from jaxsat.dynamics.cw import cw_drift
from jaxsat.envs.waypoint import EnvState, WaypointEnv, WaypointParams
from jaxsat.loop import ClosedLoop, Controller
from jaxsat.params import require_x64
from jaxsat.plants.base import Plant
from jaxsat.validation import check_positive, check_range

__all__ = ["ObstacleParams", "SafeWaypointEnv", "MAX_OBSTACLES"]

MAX_OBSTACLES = 4


def _check_interval(o: str, name: str, v, lo: float, hi: float) -> None:
    if not (isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
        raise ValueError(f"{o}.{name} must be a (low, high) pair of numbers, got {v!r}")
    if not (lo <= v[0] <= v[1] <= hi):
        raise ValueError(f"{o}.{name} must satisfy {lo} <= low <= high <= {hi}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class ObstacleParams:
    """Moving obstacles of the safe training env (see the module docstring). SI units."""

    count: int = 1  # other deputies, 0..MAX_OBSTACLES
    speed: tuple[float, float] = (0.5, 3.0)  # m/s, obstacle speed range
    cross: tuple[float, float] = (0.2, 0.8)  # crossing point, fraction of the start-goal line
    v_ref: float = 3.0  # m/s, trainee speed assumed to time the crossing (the RTA's v_c)
    time_jitter: float = 20.0  # s, +- offset of the crossing time

    def __post_init__(self):
        o = "ObstacleParams"
        c = self.count
        if not (isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= MAX_OBSTACLES):
            raise ValueError(f"{o}.count must be an int in [0, {MAX_OBSTACLES}], got {c!r}")
        _check_interval(o, "speed", self.speed, 0.0, 10.0)
        _check_interval(o, "cross", self.cross, 0.0, 1.0)
        check_positive(o, "v_ref", self.v_ref)
        check_range(o, "time_jitter", self.time_jitter, 0.0, 500.0)


class SafeWaypointEnv(WaypointEnv):
    """WaypointEnv with an RTA filter inside and moving obstacles (module docstring).

    rta: a filter ``(meas, acc, nominal, n) -> (thrust, info)`` (``jaxsat.rta.RTAFilter``) or
    None (obstacles only); penalty: weight >= 0 of |u_f - u| / f_c in the reward; obstacles:
    ObstacleParams. The filter computes in float64: JAX's 64-bit mode must be on.
    """

    metric_names = ("rta_active", "rta_intervention")

    def __init__(
        self,
        params: WaypointParams | None = None,
        plant: Plant | None = None,
        *,
        rta=None,
        penalty: float = 0.0,
        obstacles: ObstacleParams | None = None,
    ):
        super().__init__(params, plant)
        check_positive("SafeWaypointEnv", "penalty", penalty, allow_zero=True)
        if not math.isfinite(penalty):
            raise ValueError(f"SafeWaypointEnv.penalty must be finite, got {penalty!r}")
        if rta is not None:
            require_x64("SafeWaypointEnv (its RTA filter)")
        self.rta, self.penalty = rta, float(penalty)
        self.obstacles = obstacles if obstacles is not None else ObstacleParams()
        p = self.params
        self.loop = ClosedLoop(
            self.plant,
            rta=rta,
            controller=Controller(f_c=p.f_c, obs_position_scale=p.obs_position_scale),
        )

    @property
    def random_reset(self) -> bool:
        """Resets draw obstacles: every episode needs its own key."""
        return self.obstacles.count > 0

    def sample_obstacles(self, start, goal, key) -> jax.Array:
        """Hill states (K, 6) of the obstacles for a trainee going from start to goal."""
        ob, dt = self.obstacles, self._dtype
        K = ob.count
        k_u, k_d = jax.random.split(key)
        u = jax.random.uniform(k_u, (3, K), dt)
        frac = ob.cross[0] + (ob.cross[1] - ob.cross[0]) * u[0]
        line = goal - start
        crossing = start + frac[:, None] * line
        t_c = frac * jnp.linalg.norm(line) / ob.v_ref + ob.time_jitter * (2.0 * u[1] - 1.0)
        t_c = jnp.maximum(t_c, 0.0)
        d = jax.random.normal(k_d, (K, 3), dt)
        d = d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-6)
        vel = d * (ob.speed[0] + (ob.speed[1] - ob.speed[0]) * u[2])[:, None]
        return jnp.concatenate([crossing - vel * t_c[:, None], vel], axis=-1)

    # WaypointEnv hooks ---------------------------------------------------------------------
    def _initial_states(self, start, goal, key):
        own = jnp.concatenate([start, jnp.zeros(3, start.dtype)])[None]
        if self.obstacles.count == 0:
            return own, key
        k_obs, key = jax.random.split(key)
        return jnp.concatenate([own, self.sample_obstacles(start, goal, k_obs)]), key

    def _actions(self, es: EnvState, u: jax.Array) -> jax.Array:
        if self.obstacles.count == 0:
            return u[None]
        p = self.params
        meas = self.plant.observe(es.plant)[1:]
        drift = -p.mass * cw_drift(meas, p.n) / p.f_c
        return jnp.concatenate([u[None], jnp.clip(drift, -1.0, 1.0).astype(u.dtype)])

    def _penalty(self, si) -> jax.Array:
        diff = jnp.linalg.norm(si.applied[0] - si.nominal[0]) / self.params.f_c
        return (self.penalty * diff).astype(self._dtype)

    def _step_metrics(self, si) -> dict:
        return {
            "rta_active": si.rta_active[0].astype(self._dtype),
            "rta_intervention": si.intervention[0].astype(self._dtype),
        }
