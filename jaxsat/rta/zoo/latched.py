"""Stateful RTA kinds: the latched Simplex and the switching delta-v budget.

Both keep a filter state across calls: ``fs = filt.init(lead)`` (lead: the leading shape of
the states, e.g. (A,) deputies), then ``u, info, fs = filt.step(fs, state (..., 6),
u_des (..., 3), step_size)`` per control period, pure and jit/vmap-able; a new episode starts
from ``init`` again. Stateless uses (``filt(state, u_des, step_size)``) are refused: the
latch is the point.

``Latched(simplex, latch_time)``: run-time-assurance 1.18.6 ``SimplexModule`` latching
(rta/simplex.py:30-33, 69-91; line numbers below are that file's). State: intervening (the
last step used the backup) and the time latched so far. A step that follows an intervening
one is held on the backup while elapsed < latch_time (elapsed += step_size, lines 75-80);
once elapsed >= latch_time the latch resets (elapsed = 0) and the monitor decides again (line
86). The monitor is the wrapped explicit or implicit Simplex (jaxsat.rta.zoo.explicit /
implicit). latch_time 0 is the stateless Simplex. Names: the Simplex's, then "latched"
(binding: the step was held by the latch, the monitor not run).

``DeltaVSwitching``: a delta-v budget as the peer's ``SwitchingDeltaVLimitRTA``
(zoo/cwh/inspection_1v1.py:625-737): predict one step under the desired control and then
``n_steps`` steps under the backup, accumulating the thrusters' delta-v sum |u_i| dt / m
(line 694); if the prediction ends above ``limit`` switch to the backup and stay there until
the episode ends (latched, lines 700-720). The used delta-v is the filter's own state (the
sum over its outputs), so the plant state stays (..., 6). The constraint is
``delta_v_budget``: limit - used >= 0. Deliberate differences, each a peer quirk: the
prediction is the exact ZOH CW step (the peer: explicit Euler, lines 689-695); the switching
step outputs the backup (the peer assigns the backup, then overwrites it with the desired
control, lines 714-715, so its first latched step passes u_des); the backup is the stop-LQR
(jaxsat.rta.zoo.backup; the peer: an LQ tracker of the energy-matching natural motion with an
error integral, lines 661-678, 723-737, whose integral it advances once per predicted step
after the trigger, lines 708-711); the latch is cleared by ``init`` (the peer's class has no
reset of ``latched``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.params import require_x64
from jaxsat.rta.zoo.backup import CWHSystem, StopLQR
from jaxsat.rta.zoo.base import ZooInfo, check_step_size
from jaxsat.rta.zoo.constraints import Constraint

__all__ = ["DeltaVSwitching", "DeltaVState", "LatchState", "Latched", "delta_v_budget"]


def delta_v_budget(state, *, limit, index):
    """limit - state[..., index] -> (...) m/s: the delta-v budget left, the used delta-v at
    ``index`` of the state (the peer's inspection state: index 7, inspection_1v1.py:120-128;
    ``DeltaVSwitching``: its own [x (6), used] state, index 6)."""
    return limit - state[..., index]


@struct.dataclass
class LatchState:
    """Per state (lead): intervening () bool (the last step used the backup), elapsed () s."""

    intervening: jax.Array
    elapsed: jax.Array


@struct.dataclass
class DeltaVState:
    """Per state (lead): latched () bool, used () m/s (sum of |u_i| dt / m over the outputs)."""

    latched: jax.Array
    used: jax.Array


def _flatten(filt, fs, state, u_des, step_size, one):
    require_x64(type(filt).__name__)
    dt = check_step_size(step_size)
    state = jnp.asarray(state, jnp.float64)
    u_des = jnp.asarray(u_des, jnp.float64)
    if state.shape[-1:] != (6,) or u_des.shape != state.shape[:-1] + (3,):
        raise ValueError(
            f"{type(filt).__name__}: state must be (..., 6) and u_des (..., 3) with the same "
            f"leading axes, got {state.shape} and {u_des.shape}"
        )
    lead = state.shape[:-1]
    flat = jax.tree.map(lambda a: jnp.broadcast_to(a, lead).reshape(-1), fs)
    u, info, fs2 = jax.vmap(one, in_axes=(0, 0, 0, None))(
        flat, state.reshape(-1, 6), u_des.reshape(-1, 3), dt
    )

    def back(a):
        return a.reshape(*lead, *a.shape[1:])

    return back(u), jax.tree.map(back, info), jax.tree.map(back, fs2)


def _refuse(filt):
    raise TypeError(
        f"{type(filt).__name__} keeps a state across steps: call init(lead) once per episode "
        "and step(fs, state, u_des, step_size) every step"
    )


@dataclasses.dataclass(frozen=True)
class Latched:
    """The Simplex ``simplex`` (ExplicitSimplex or ImplicitSimplex) latched onto its backup
    for ``latch_time`` s after each switch (module docstring)."""

    simplex: object
    latch_time: float = 0.0

    def __post_init__(self):
        v = self.latch_time
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= 0 and v == v):
            raise ValueError(f"Latched.latch_time must be a number of seconds >= 0, got {v!r}")
        object.__setattr__(self, "latch_time", float(v))

    @property
    def system(self):
        return self.simplex.system

    @property
    def names(self) -> tuple[str, ...]:
        return (*self.simplex.names, "latched")

    def init(self, lead=()) -> LatchState:
        return LatchState(intervening=jnp.zeros(lead, bool), elapsed=jnp.zeros(lead, jnp.float64))

    def _one(self, fs, state, u_des, dt):
        unlatch = fs.intervening & (fs.elapsed >= self.latch_time)
        latched = fs.intervening & ~unlatch
        elapsed = jnp.where(unlatch, 0.0, jnp.where(latched, fs.elapsed + dt, fs.elapsed))
        u_m, info = self.simplex._one(state, u_des, dt)
        u_max = self.simplex.u_max
        u_b = jnp.clip(self.simplex.backup(state), -u_max, u_max)
        u = jnp.where(latched, u_b, u_m)
        binding = jnp.concatenate([info.binding & ~latched, latched[None]])
        out = ZooInfo(
            active=latched | info.active,
            intervention=jnp.linalg.norm(u - u_des),
            binding=binding,
            values=info.values,
            violation=info.violation,
        )
        return u, out, LatchState(intervening=latched | info.active, elapsed=elapsed)

    def step(self, fs: LatchState, state, u_des, step_size):
        """One control period -> (u (..., 3) N, ZooInfo, next LatchState)."""
        return _flatten(self, fs, state, u_des, step_size, self._one)

    def __call__(self, state, u_des, step_size):
        _refuse(self)


@dataclasses.dataclass(frozen=True)
class DeltaVSwitching:
    """Switching delta-v budget of ``limit`` m/s on ``system`` (module docstring): the
    prediction covers one step of the desired control and ``n_steps`` steps of ``backup``;
    |u_i| <= u_max N."""

    system: CWHSystem
    backup: StopLQR
    limit: float = 20.0
    n_steps: int = 500
    u_max: float = 1.0

    def __post_init__(self):
        v = self.limit
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"DeltaVSwitching.limit must be a finite number > 0 m/s, got {v!r}")
        k = self.n_steps
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 100_000:
            raise ValueError(f"DeltaVSwitching.n_steps must be an int in [0, 100000], got {k!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return ("delta_v",)

    @property
    def constraint(self) -> Constraint:
        """The budget on the state [x (6), used]: h = limit - used >= 0."""
        return Constraint(
            "delta_v", delta_v_budget, (("limit", float(self.limit)), ("index", 6)), alpha=()
        )

    def init(self, lead=()) -> DeltaVState:
        return DeltaVState(latched=jnp.zeros(lead, bool), used=jnp.zeros(lead, jnp.float64))

    def predicted_use(self, state, u_des, used, dt: float):
        """The delta-v used at the end of the prediction -> () m/s."""
        m, s = self.system.m, self.system
        x1 = s.step(state, u_des, dt)
        dv1 = used + jnp.sum(jnp.abs(u_des)) * dt / m

        def body(carry, _):
            x, dv = carry
            ub = jnp.clip(self.backup(x), -self.u_max, self.u_max)
            return (s.step(x, ub, dt), dv + jnp.sum(jnp.abs(ub)) * dt / m), None

        (_, dv), _ = jax.lax.scan(body, (x1, dv1), None, length=self.n_steps)
        return dv

    def _one(self, fs, state, u_des, dt):
        c = self.constraint
        end = self.predicted_use(state, u_des, fs.used, dt)
        over = c.value(jnp.concatenate([state, end[None]])) < 0
        switch = fs.latched | over
        u_b = jnp.clip(self.backup(state), -self.u_max, self.u_max)
        u = jnp.clip(jnp.where(switch, u_b, u_des), -self.u_max, self.u_max)
        used = fs.used + jnp.sum(jnp.abs(u)) * dt / self.system.m
        info = ZooInfo(
            active=switch,
            intervention=jnp.linalg.norm(u - u_des),
            binding=switch[None],
            values=c.value(jnp.concatenate([state, fs.used[None]]))[None],
            violation=jnp.maximum(used - self.limit, 0.0),
        )
        return u, info, DeltaVState(latched=switch, used=used)

    def step(self, fs: DeltaVState, state, u_des, step_size):
        """One control period -> (u (..., 3) N, ZooInfo, next DeltaVState)."""
        return _flatten(self, fs, state, u_des, step_size, self._one)

    def __call__(self, state, u_des, step_size):
        _refuse(self)
