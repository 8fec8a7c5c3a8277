"""The one closed-loop step under every driver: observe -> policy -> filter -> plant -> info.

    loop = ClosedLoop(plant, policy=policy, rta=RTAFilter(), controller=Controller())
    ls = loop.init(rel0 (A, 6), key)                  # LoopState
    ls, info = loop.step(ls, loop.act(ls, goal))      # one control period, StepInfo

``WaypointEnv`` adds reward and termination on top of ``step`` (its action comes from outside);
the scenario runner (``jaxsat.tasks.waypoints``) sequences waypoints on ``act`` + ``step``; the
RTA harnesses, the baseline's Exp-1 legs, the gymnasium adapters and the sweeps run through
them. ``ClosedLoop`` is a pytree: the plant's, the filter's and the controller's numbers and
the policy's weights are data (jit arguments, vmappable); every structural choice (the policy's
network, the plant's and filter's modes) is static.

Time always comes from the plant (``plant.elapsed``); a stochastic plant gets a fresh key every
step. Dtypes follow the plant's true state (float32 for training, float64 for evaluation); the
policy always sees float32.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.constants import F_C, OBS_POSITION_SCALE
from jaxsat.params import config, normalize_field
from jaxsat.plants.base import Envelope
from jaxsat.validation import check_positive

__all__ = [
    "Controller",
    "ClosedLoop",
    "FunctionPolicy",
    "LoopState",
    "as_policy",
    "StepInfo",
    "policy_input",
    "tree_where",
    "horizon_steps",
]


@config
class Controller:
    """Controller-side constants of a policy: thrust f_c (N) per unit action, and the
    observation position scale (m) of O = ((dr - dr_g) / scale, dv). Data (vmappable)."""

    f_c: float = F_C
    obs_position_scale: float = OBS_POSITION_SCALE

    def __post_init__(self):
        check_positive("Controller", "f_c", self.f_c)
        check_positive("Controller", "obs_position_scale", self.obs_position_scale)


@struct.dataclass
class LoopState:
    """Plant state, the key of the next plant step, the measured acceleration (A, 3)
    (measured velocity difference over the last tick; the RTA filter's input), m/s^2, and the
    thrust applied last tick (A, 3) N (None: zero), which a latency-aware filter needs: the
    plant holds it until the new action takes effect."""

    plant: Any
    key: jax.Array
    acc: jax.Array
    held: Any = None


@struct.dataclass
class StepInfo:
    """What one step did, per deputy (A = number of deputies).

    t () plant clock after the step, s; duration () length of the step on the plant clock, s;
    meas_prev / meas (A, 6) the measurement before (what the policy saw) and after;
    true_prev / true (A, 6) ground-truth Hill states before and after; nominal / applied (A, 3)
    policy and filtered thrust, N; delta_v (A,) |applied| / m * duration, m/s; rta_active (A,)
    1 where the filter changed the action; intervention (A,) |applied - nominal|, N;
    rta_fault (A,) 1 where a non-finite input forced the safe action; rta_residual (A,) QP
    optimality residual, N; envelope: the plant's true-state extremes over the step's
    integrator substeps (``Plant.envelope``: min separations, peak speeds between ticks).
    """

    t: jax.Array
    duration: jax.Array
    meas_prev: jax.Array
    meas: jax.Array
    true_prev: jax.Array
    true: jax.Array
    nominal: jax.Array
    applied: jax.Array
    delta_v: jax.Array
    rta_active: jax.Array
    intervention: jax.Array
    rta_fault: jax.Array
    rta_residual: jax.Array
    envelope: Envelope


def policy_input(meas: jax.Array, goal: jax.Array, scale, dtype=jnp.float32) -> jax.Array:
    """Policy observation ((dr - dr_g) / scale, dv) (..., 6) from meas (..., 6) and goal
    (..., 3) m; computed in meas's dtype, then cast to dtype (policies take float32)."""
    pos = (meas[..., :3] - goal) / scale
    return jnp.concatenate([pos, meas[..., 3:]], axis=-1).astype(dtype)


def tree_where(mask: jax.Array, new, old):
    """Per-element select over two pytrees: `new` where mask (leading dims) else `old`."""

    def sel(a, b):
        m = jnp.reshape(mask, mask.shape + (1,) * (a.ndim - mask.ndim))
        return jnp.where(m, a, b)

    return jax.tree.map(sel, new, old)


#: The longest loop a runner compiles (policy steps): ~116 days of 1 s ticks.
MAX_STEPS = 10_000_000


def horizon_steps(horizon_s: float, dt: float) -> int:
    """Static loop length for a horizon of horizon_s s at a nominal period dt s: ticks may be
    shorter than dt (timing jitter), so 25% headroom plus 10. ValueError above MAX_STEPS."""
    steps = horizon_s / dt * 1.25
    if not math.isfinite(steps) or steps + 10 > MAX_STEPS:
        raise ValueError(
            f"a horizon of {horizon_s:g} s (every waypoint task timing out) is {steps:.3g} "
            f"policy steps of {dt:g} s, more than the {MAX_STEPS:,} a run may take: lower "
            "waypoint_timeout or the number of waypoints"
        )
    return int(math.ceil(steps)) + 10


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class FunctionPolicy:
    """A plain ``obs -> action`` function as a policy: no weights, the function is structure
    (one program per function object)."""

    fn: Callable

    def __call__(self, obs):
        return self.fn(obs)


def as_policy(policy):
    """A policy as a jit argument: a pytree policy (weights as leaves) or None as it is, a plain
    ``obs -> action`` function wrapped in ``FunctionPolicy``. TypeError if not callable."""
    leaves = [] if policy is None else jax.tree_util.tree_leaves(policy)
    if policy is None or not (len(leaves) == 1 and leaves[0] is policy):
        return policy
    if not callable(policy):
        raise TypeError(f"a policy must be callable, got {type(policy).__name__}")
    return FunctionPolicy(policy)


@config
class ClosedLoop:
    """A plant, an optional policy (obs (A, 6) float32 -> action (A, 3) in [-1, 1]), an
    optional RTA filter ``(meas, acc, nominal, n) -> (thrust, RTAInfo)`` and the controller
    constants, composed into one step (see the module docstring).

    The policy is data: a pytree policy (``jaxsat.policy.LoadedPolicy``: static
    apply function, weights as leaves) runs every policy of one network in one program; a plain
    function is wrapped in ``FunctionPolicy`` (structure)."""

    plant: Any
    policy: Any = None
    rta: Any = None
    controller: Controller = Controller()

    def __post_init__(self):
        normalize_field(self, "policy", as_policy(self.policy))

    def init(self, rel0: jax.Array, key: jax.Array) -> LoopState:
        """Loop state from Hill relative states rel0 (A, 6)."""
        k_init = key
        if self.plant.stochastic:
            k_init, key = jax.random.split(key)
        ps = self.plant.init(rel0, k_init)
        true = self.plant.true_state(ps)
        zero = jnp.zeros(true.shape[:-1] + (3,), true.dtype)
        return LoopState(plant=ps, key=key, acc=zero, held=zero)

    def observe(self, ls: LoopState) -> jax.Array:
        """The controller's measurement (A, 6)."""
        return self.plant.observe(ls.plant)

    def act(self, ls: LoopState, goal: jax.Array) -> jax.Array:
        """The policy's action (A, 3) for goals (A, 3) m."""
        meas = self.observe(ls)
        return self.policy(policy_input(meas, goal, self.controller.obs_position_scale))

    def step(self, ls: LoopState, action: jax.Array) -> tuple[LoopState, StepInfo]:
        """One control period under action (A, 3) (clipped to [-1, 1], thrust = f_c action),
        through the filter when there is one -> (state, StepInfo)."""
        plant, ps = self.plant, ls.plant
        meas = plant.observe(ps)
        true_prev = plant.true_state(ps)
        dtype = true_prev.dtype
        nominal = jnp.clip(jnp.asarray(action, dtype), -1.0, 1.0) * self.controller.f_c
        zero = jnp.zeros(nominal.shape[:-1], dtype)
        if self.rta is not None:
            if getattr(self.rta, "latency_aware", False):  # it predicts the held action
                held = jnp.zeros_like(nominal) if ls.held is None else ls.held
                applied, info = self.rta(meas, ls.acc, nominal, plant.n, held=held)
            else:
                applied, info = self.rta(meas, ls.acc, nominal, plant.n)
            applied = applied.astype(dtype)
            active, interv = info.active.astype(dtype), info.intervention.astype(dtype)
            fault, residual = info.fault.astype(dtype), info.residual.astype(dtype)
        else:
            applied, active, interv, fault, residual = nominal, zero, zero, zero, zero
        key = k_step = ls.key
        if plant.stochastic:
            key, k_step = jax.random.split(ls.key)
        ps2 = plant.step(ps, applied, k_step)
        t2 = plant.elapsed(ps2)
        duration = (t2 - plant.elapsed(ps)).astype(dtype)
        meas2 = plant.observe(ps2)
        acc = (meas2[..., 3:] - meas[..., 3:]) / jnp.maximum(duration, 1e-9)
        info = StepInfo(
            t=t2,
            duration=duration,
            meas_prev=meas,
            meas=meas2,
            true_prev=true_prev,
            true=plant.true_state(ps2),
            nominal=nominal,
            applied=applied,
            delta_v=jnp.linalg.norm(applied, axis=-1) / plant.mass * duration,
            rta_active=active,
            intervention=interv,
            rta_fault=fault,
            rta_residual=residual,
            envelope=plant.envelope(ps, applied, ps2),
        )
        held = None if ls.held is None else applied.astype(ls.held.dtype)
        return LoopState(plant=ps2, key=key, acc=acc.astype(ls.acc.dtype), held=held), info
