"""Multi-agent translational inspection as a brax Env (PettingZoo: ``jaxsat.pettingzoo``).

N deputies of one CW plant (``jaxsat.loop.ClosedLoop``) inspect one shared pool of points
under the single-deputy task's camera, Sun, k-means and numbers (``jaxsat.envs.inspection``,
its corrected defaults): a point any deputy sees is inspected for all. Arrays per deputy:
observation (N, 11) (its own state, the Sun angle, the shared count and the unit vector to
the cluster nearest it, one k-means of the shared pool per step), action (N, 3), reward (N,),
``info["status"]`` (N,); ``done`` () ends the episode.

Reward (each deputy): points_reward x the step's new points (shared, as the peer's
``pettingzoo/inspection/multi_inspection_v0.py`` pays every agent), -0.01 x its thrusters'
delta-v, +1 to every deputy on success, -1 for its crash (d < crash_radius), leaving the bounds
or a collision (another deputy closer than ``collision_radius`` = 10 m). The episode ends for
all on success (every point seen), on any failure (terminated) or at the time limit
(truncated). Status codes as docking's (6: "Collision").
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from jaxsat.envs.docking import CRASH, OUT_OF_BOUNDS, SUCCESS, TIMEOUT
from jaxsat.envs.inspection import (
    KMAX,
    InspectionEnv,
    InspectionState,
    InspectionTaskParams,
    illuminated,
    inspect,
    kmeans,
    nearest_direction,
    point_weights,
    sun_position,
)
from jaxsat.envs.multidocking import COLLISION, MAX_DEPUTIES
from jaxsat.loop import ClosedLoop, Controller, LoopState
from jaxsat.plants.cw import CWPlant
from jaxsat.validation import check_int, check_positive, check_vector

__all__ = ["MultiInspectionParams", "MultiInspectionEnv"]


@dataclasses.dataclass(frozen=True)
class MultiInspectionParams(InspectionTaskParams):
    """The single-deputy defaults plus the number of deputies and the collision radius, m
    (peer-compatible mode is not offered: the peer's PettingZoo env differs in its step, its
    horizon and its success count, module docstring of ``jaxsat.envs.inspection``)."""

    num_deputies: int = 2
    collision_radius: float = 10.0

    def __post_init__(self):
        super().__post_init__()
        o = "MultiInspectionParams"
        check_int(o, "num_deputies", self.num_deputies, 1, MAX_DEPUTIES)
        check_positive(o, "collision_radius", self.collision_radius)
        if self.peer_compatible:
            raise ValueError(f"{o}.peer_compatible must be False (no peer-compatible mode)")

    def check_deputies(self, deputies, sun_angle, owner="MultiInspectionEnv.reset_to"):
        """Starts (N, 6) and the Sun angle validated as ``check_start`` each."""
        s = check_vector(owner, "deputies", deputies, (self.num_deputies, 6))
        a = 0.0
        for row in s:
            _, a = self.check_start(row, sun_angle, owner)
        return s, a


class MultiInspectionEnv(Env):
    """brax Env of the multi-agent inspection task (module docstring)."""

    #: as InspectionEnv's: a start runs the k-means from scratch
    reset_budget_fraction = 1 / 32
    reward_terms = ("observed_points", "delta_v", "success", "crash", "out_of_bounds", "collision")

    def __init__(self, params: MultiInspectionParams | None = None):
        self.params = p = params if params is not None else MultiInspectionParams()
        self.single = InspectionEnv(p)  # its points and observation bounds
        self.plant = CWPlant(n=p.n, dt=p.dt, mass=p.mass, dtype=p.dtype, increment=True)
        self.loop = ClosedLoop(self.plant, controller=Controller(f_c=p.f_c))
        self._dtype = jnp.dtype(p.dtype)

    @property
    def num_deputies(self) -> int:
        return self.params.num_deputies

    @property
    def observation_size(self) -> int:
        return 11  # per deputy

    @property
    def action_size(self) -> int:
        return 3  # per deputy

    @property
    def backend(self) -> str:
        return "jaxsat"

    def reset(self, rng: jax.Array) -> State:
        k_start, k_loop = jax.random.split(rng)
        u = jax.random.uniform(k_start, (self.num_deputies, 7), self._dtype)
        deputies, suns = jax.vmap(self.single.start_from_uniform)(u)
        return self.reset_to(deputies, suns[0], k_loop)

    def reset_to(self, deputies, sun_angle, key) -> State:
        """Episode from starts (N, 6) m, m/s and the Sun angle () rad (validated when
        concrete)."""
        if not isinstance(deputies, jax.core.Tracer) and not isinstance(sun_angle, jax.core.Tracer):
            self.params.check_deputies(deputies, sun_angle)
        dt, N = self._dtype, self.num_deputies
        ls = self.loop.init(jnp.asarray(deputies, dt), key)
        pts = self.single.points
        sun = jnp.asarray(sun_angle, dt)
        cams = self.plant.true_state(ls.plant)[:, :3]
        seen = self._seen(cams, sun, jnp.zeros(len(pts), bool))
        zeros = jnp.zeros(N, dt)
        st = InspectionState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            inspected=seen,
            sun=sun,
            centers=jnp.zeros((KMAX, 3), dt),
            k=jnp.zeros((), jnp.int32),
            kkey=jax.random.fold_in(key, 1),
            status=jnp.zeros(N, jnp.int32),
            delta_v=zeros,
            weights=point_weights(pts, jnp.asarray([1.0, 0.0, 0.0], dt)),
            priority=jnp.asarray([1.0, 0.0, 0.0], dt),
        )
        st, obs = self._observe(st, cams)
        info = {"status": st.status, "terminated": zeros, "truncated": zeros}
        info.update({k: zeros for k in self.reward_terms})
        info["inspected"] = jnp.sum(seen).astype(jnp.int32)
        zero = jnp.zeros((), dt)
        return State(st, obs, zeros, zero, {"success": zero, "collision": zero}, info)

    def _seen(self, cams, sun, inspected):
        p = self.params
        look = jax.vmap(inspect, in_axes=(None, 0, None, None, None))
        now = look(self.single.points, cams, sun_position(sun), p.radius, p.fov)
        return inspected | now.any(0)

    def _observe(self, st: InspectionState, cams):
        """One k-means of the shared pool, the nearest cluster per deputy -> (state, obs)."""
        p, dt = self.params, self._dtype
        pts = self.single.points
        cand = ~st.inspected & illuminated(pts, sun_position(st.sun), p.radius)
        kkey, sub = jax.random.split(st.kkey)
        centers, k = kmeans(pts, cand, st.centers, st.k, sub, p.kmeans_max_iter)
        m = jnp.sum(cand)
        u = jax.vmap(nearest_direction, in_axes=(None, None, None, 0))(centers, k, m, cams)
        st = st.replace(centers=centers, k=k, kkey=kkey)
        rel = self.plant.true_state(st.plant)
        N = self.num_deputies
        sun = jnp.broadcast_to(jnp.mod(st.sun, 2 * jnp.pi), (N, 1))
        count = jnp.broadcast_to(jnp.sum(st.inspected).astype(dt), (N, 1))
        obs = jnp.concatenate([rel.astype(dt), sun.astype(dt), count, u.astype(dt)], -1)
        return st, obs

    def step(self, state: State, action: jax.Array) -> State:
        p, dt, N = self.params, self._dtype, self.num_deputies
        st: InspectionState = state.pipeline_state
        u = jnp.clip(jnp.asarray(action, dt), -1.0, 1.0)
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        ls, si = self.loop.step(LoopState(st.plant, st.key, st.acc, st.held), u)
        rel, thrust, t = si.true, si.applied, si.t
        sun = st.sun + p.n * p.dt
        seen = self._seen(rel[:, :3], sun, st.inspected)
        gained = (jnp.sum(seen) - jnp.sum(st.inspected)).astype(dt)
        pos = rel[:, :3]
        d = jnp.linalg.norm(pos, axis=-1)
        sep = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1)
        collide = ((sep < p.collision_radius) & ~jnp.eye(N, dtype=bool)).any(-1)
        crash, oob = d < p.crash_radius, d > p.max_distance
        fail = crash | oob | collide
        success = jnp.sum(seen) >= p.threshold
        term = fail.any() | success
        timeout = (t >= p.max_time - 1e-6 * p.dt) & ~term
        terms = {
            "observed_points": jnp.full(N, p.points_reward * gained, dt),
            "delta_v": -p.delta_v_weight * jnp.sum(jnp.abs(thrust), -1) / p.mass * p.dt,
            "success": jnp.full(N, jnp.where(success, 1.0, 0.0), dt),
            "crash": -1.0 * crash,
            "out_of_bounds": -1.0 * oob,
            "collision": -1.0 * collide,
        }
        reward = sum(terms[k] for k in self.reward_terms)
        status = jnp.where(success, SUCCESS, st.status)
        status = jnp.where(timeout, TIMEOUT, status)
        status = jnp.where(collide, COLLISION, status)
        status = jnp.where(oob, OUT_OF_BOUNDS, status)
        status = jnp.where(crash, CRASH, status).astype(jnp.int32)
        st = st.replace(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            inspected=seen,
            sun=sun.astype(dt),
            status=status,
            delta_v=st.delta_v + (jnp.sum(jnp.abs(thrust), -1) / p.mass * p.dt).astype(dt),
        )
        st, obs = self._observe(st, pos)
        info = dict(state.info)
        info.update({k: jnp.asarray(terms[k]).astype(dt) for k in self.reward_terms})
        info["status"] = status
        info["terminated"] = jnp.full(N, term, dt)
        info["truncated"] = jnp.full(N, timeout, dt)
        info["inspected"] = jnp.sum(seen).astype(jnp.int32)
        metrics = dict(state.metrics)
        metrics |= {"success": success.astype(dt), "collision": collide.any().astype(dt)}
        return state.replace(
            pipeline_state=st,
            obs=obs,
            reward=reward.astype(dt),
            done=(term | timeout).astype(dt),
            metrics=metrics,
            info=info,
        )

    def start_from_options(self, options) -> tuple[np.ndarray, np.ndarray]:
        """reset(options={"deputies": (N, 6), "sun_angle": a}) (m, m/s, rad) -> reset_to's
        (deputies, sun_angle), validated."""
        if not isinstance(options, dict) or set(options) != {"deputies", "sun_angle"}:
            got = sorted(options) if isinstance(options, dict) else options
            raise ValueError(
                f"reset options must be {{'deputies': (N, 6), 'sun_angle': a}}, got {got!r}"
            )
        s, a = self.params.check_deputies(options["deputies"], options["sun_angle"], "reset option")
        return s.astype(self.params.dtype), np.asarray(a, self.params.dtype)
