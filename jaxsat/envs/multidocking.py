"""Multi-deputy docking (safe-autonomy-sims 4.2.3 ``MultiDocking-v0``) as a brax Env.

N deputies dock on the chief under the single-deputy task's dynamics, observation, reward
terms and end conditions (``jaxsat.envs.docking``), all on one closed loop over the CW plant
(deputies 0..N-1 of one ``CWPlant``). Arrays per deputy: observation (N, 8), action (N, 3),
reward (N,), ``info["status"]`` (N,); ``done`` () ends the episode.

Default (the peer's CoRL multi-agent docking task, ``configs/multiagent-docking/
environment.yml:58-72``): two deputies closer than ``collision_radius`` = 0.5 m collide (a -1
``collision`` reward term each, status 6 "Collision") and end the episode; a deputy that docks
is out of the episode (no thrust, no reward, no further checks) while the others go on; the
episode ends when every deputy has docked (success), on any failure (crash, out of bounds,
velocity violation, collision) or at the time limit; each deputy sums its own speed-limit
excess.

``peer_compatible=True`` reproduces the peer's PettingZoo env
(``safe_autonomy_sims/pettingzoo/docking/multidocking_v0.py``): no collision check; one
speed-limit excess summed over all deputies, each deputy's check seeing the sum up to itself in
deputy order (:367-374); the first deputy to end (docked included) ends the episode for all
(:233-238); the status chain crash > out of bounds > timeout > velocity violation > success
(:379-388); starts on the z >= 0 half-sphere, dV the change of speed, t > max_time.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from jaxsat.envs.docking import (
    CRASH,
    OUT_OF_BOUNDS,
    SUCCESS,
    TIMEOUT,
    VELOCITY,
    DockingEnv,
    DockingParams,
    docking_terms,
    status_code,
)
from jaxsat.loop import ClosedLoop, Controller, LoopState
from jaxsat.plants.cw import CWPlant
from jaxsat.validation import check_int, check_positive, check_vector

__all__ = ["MultiDockingParams", "MultiDockingEnv", "MultiDockingState", "COLLISION"]

#: status code of a deputy-deputy collision (``STATUS_NAMES[6]``)
COLLISION = 6
MAX_DEPUTIES = 64


@dataclasses.dataclass(frozen=True)
class MultiDockingParams(DockingParams):
    """The single-deputy defaults plus the number of deputies and the collision radius, m."""

    num_deputies: int = 2
    collision_radius: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        check_int("MultiDockingParams", "num_deputies", self.num_deputies, 1, MAX_DEPUTIES)
        check_positive("MultiDockingParams", "collision_radius", self.collision_radius)

    def check_deputies(self, deputies, owner: str = "MultiDockingEnv.reset_to") -> np.ndarray:
        """Starts (N, 6) validated as ``check_deputy`` each -> float64 (N, 6)."""
        s = check_vector(owner, "deputies", deputies, (self.num_deputies, 6))
        for row in s:
            self.check_deputy(row, owner)
        return s


@struct.dataclass
class MultiDockingState:
    """brax pipeline_state: plant state, loop key, acc (N, 3), held (N, 3), per-deputy summed
    speed-limit excess (N,) m/s (peer-compatible: the shared sum in every entry), status (N,),
    docked (N,) bool (out of the episode) and thruster delta-v (N,) m/s."""

    plant: Any
    key: jax.Array
    acc: jax.Array
    held: Any
    violation: jax.Array
    status: jax.Array
    docked: jax.Array
    delta_v: jax.Array


class MultiDockingEnv(Env):
    """brax Env of the multi-deputy docking task (module docstring)."""

    reward_terms = DockingEnv.reward_terms + ("collision",)

    def __init__(self, params: MultiDockingParams | None = None):
        self.params = p = params if params is not None else MultiDockingParams()
        self.single = DockingEnv(p)  # its start sampler and observation
        self.plant = CWPlant(n=p.n, dt=p.dt, mass=p.mass, dtype=p.dtype, increment=True)
        self.loop = ClosedLoop(self.plant, controller=Controller(f_c=p.f_c))
        self._dtype = jnp.dtype(p.dtype)

    @property
    def num_deputies(self) -> int:
        return self.params.num_deputies

    @property
    def observation_size(self) -> int:
        return 8  # per deputy

    @property
    def action_size(self) -> int:
        return 3  # per deputy

    @property
    def backend(self) -> str:
        return "jaxsat"

    def reset(self, rng: jax.Array) -> State:
        k_start, k_loop = jax.random.split(rng)
        u = jax.random.uniform(k_start, (self.num_deputies, 6), self._dtype)
        return self.reset_to(jax.vmap(self.single.start_from_uniform)(u), k_loop)

    def reset_to(self, deputies: jax.Array, key: jax.Array) -> State:
        """Episode from given starts (N, 6) m, m/s (validated when concrete)."""
        if not isinstance(deputies, jax.core.Tracer):
            self.params.check_deputies(deputies)
        dt, N = self._dtype, self.num_deputies
        ls = self.loop.init(jnp.asarray(deputies, dt), key)
        zeros = jnp.zeros(N, dt)
        ms = MultiDockingState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            violation=zeros,
            status=jnp.zeros(N, jnp.int32),
            docked=jnp.zeros(N, bool),
            delta_v=zeros,
        )
        obs = jax.vmap(self.single._obs)(self.plant.true_state(ls.plant))
        info = {"status": ms.status, "terminated": zeros, "truncated": zeros}
        info.update({k: zeros for k in self.reward_terms})
        zero = jnp.zeros((), dt)
        metrics = {"success": zero, "collision": zero}
        return State(ms, obs, zeros, zero, metrics, info)

    def start_from_options(self, options) -> tuple[np.ndarray]:
        """reset(options={"deputies": (N, 6)}) (m, m/s) -> reset_to's (deputies,), validated
        (``MultiDockingParams.check_deputies``)."""
        starts = self.params.check_deputies(options["deputies"], "reset option")
        return (starts.astype(self.params.dtype),)

    def step(self, state: State, action: jax.Array) -> State:
        p, dt = self.params, self._dtype
        ms: MultiDockingState = state.pipeline_state
        u = jnp.clip(jnp.asarray(action, dt), -1.0, 1.0)
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        if not p.peer_compatible:  # a docked deputy is out of the episode
            u = jnp.where(ms.docked[:, None], 0.0, u)
        ls, si = self.loop.step(LoopState(ms.plant, ms.key, ms.acc, ms.held), u)
        prev, rel, thrust = si.true_prev, si.true, si.applied
        end = self._peer_end if p.peer_compatible else self._end
        reward, term, trunc, done, status, violation, docked, terms, collide = end(
            ms, prev, rel, thrust, si.t
        )
        ms = MultiDockingState(
            plant=ls.plant,
            key=ls.key,
            acc=ls.acc,
            held=ls.held,
            violation=violation.astype(dt),
            status=status,
            docked=docked,
            delta_v=ms.delta_v + (jnp.sum(jnp.abs(thrust), -1) / p.mass * p.dt).astype(dt),
        )
        info = dict(state.info)
        shape = (self.num_deputies,)  # the time-limit term is one number for every deputy
        info.update({k: jnp.broadcast_to(terms[k], shape).astype(dt) for k in self.reward_terms})
        info["status"] = status
        info["terminated"] = term.astype(dt)
        info["truncated"] = trunc.astype(dt)
        metrics = dict(state.metrics)  # keeps what wrappers added (brax: "reward")
        metrics |= {
            "success": (done & (status == SUCCESS).all()).astype(dt),
            "collision": collide.any().astype(dt),
        }
        return state.replace(
            pipeline_state=ms,
            obs=jax.vmap(self.single._obs)(rel),
            reward=reward.astype(dt),
            done=done.astype(dt),
            metrics=metrics,
            info=info,
        )

    def _peer_end(self, ms, prev, rel, thrust, t):
        """The peer's multidocking step (module docstring)."""
        p = self.params
        zeros = jnp.zeros_like(ms.violation)
        terms, f, excess = docking_terms(p, prev, rel, thrust, t, zeros)
        total = ms.violation[0] + jnp.cumsum(excess)  # the shared sum, in deputy order
        f["over"] = total > p.max_v_violation
        terms["collision"] = zeros
        ended = f["docked"] | f["crash"] | f["oob"] | f["over"] | f["timeout"]
        done = ended.any()  # the first deputy to end ends the episode (:233-238)
        flag = jnp.broadcast_to(done, ended.shape)
        reward = sum(terms[k] for k in self.reward_terms)
        status = self._peer_status(f, ms.status)
        violation = jnp.full_like(ms.violation, total[-1])
        no = jnp.zeros_like(ended)
        return reward, flag, flag, done, status, violation, ms.docked | flag, terms, no

    def _end(self, ms, prev, rel, thrust, t):
        """The default multidocking step (module docstring)."""
        p, N = self.params, self.num_deputies
        active = ~ms.docked
        terms, f, violation = docking_terms(p, prev, rel, thrust, t, ms.violation)
        pos = rel[:, :3]
        dist = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1)
        pair = active[:, None] & active[None] & ~jnp.eye(N, dtype=bool)
        collide = (pair & (dist < p.collision_radius)).any(-1)
        fail = (f["crash"] | f["oob"] | f["over"] | collide) & active
        new_dock = f["docked"] & active & ~fail
        docked = ms.docked | new_dock
        time_up = t >= p.max_time - 1e-6 * p.dt
        f["timeout"] = time_up & active & ~new_dock & ~fail.any()
        terms["timeout"] = -1.0 * f["timeout"]
        terms["collision"] = -1.0 * collide
        done = fail.any() | docked.all() | f["timeout"].any()
        reward = jnp.where(active, sum(terms[k] for k in self.reward_terms), 0.0)
        term = active & (new_dock | fail.any())
        trunc = f["timeout"]
        status = jnp.where(collide, COLLISION, status_code(f, ms.status))
        status = jnp.where(active, status, ms.status).astype(jnp.int32)
        violation = jnp.where(active, violation, ms.violation)
        return reward, term, trunc, done, status, violation, docked, terms, collide

    @staticmethod
    def _peer_status(f, prev):
        """The peer's elif chain (multidocking_v0.py:379-388): crash > out of bounds >
        timeout > velocity violation > success > prev."""
        s = jnp.where(f["docked"], SUCCESS, prev)
        s = jnp.where(f["over"], VELOCITY, s)
        s = jnp.where(f["timeout"], TIMEOUT, s)
        s = jnp.where(f["oob"], OUT_OF_BOUNDS, s)
        return jnp.where(f["crash"], CRASH, s).astype(jnp.int32)
