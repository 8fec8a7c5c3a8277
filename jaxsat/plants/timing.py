"""Asynchronous control timing (SPEC section 3): plant substeps, jittered policy period, latency.

One policy tick k starts at t_k with an observation. The tick lasts T_k = period + jitter * U(-1, 1)
(i.i.d., drawn from the tick's key). The action computed from the observation at t_k takes effect
at t_k + latency; until then the previous action is held (zero-order hold throughout). The plant
integrates each of the two segments [t_k, t_k + latency] and [t_k + latency, t_k + T_k] with a
static number of equal substeps no longer than ``substep``:

    n_hold = ceil(latency / substep),   n_new = ceil((period + jitter - latency) / substep).

With jitter = latency = 0 and substep = period a tick is one plant step of the period: the
synchronous plant. Generic over plants: any plant with ``advance(state, thrust, h, nsteps)``
(constant thrust, nsteps static, h traced) can use ``timed_tick``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jaxsat.constants import DT
from jaxsat.params import config
from jaxsat.validation import check_positive, check_range

__all__ = ["Timing", "timed_tick"]

#: Most plant substeps per policy tick (the integrator's inner loop is unrolled by count)
MAX_SUBSTEPS = 10_000
_EPS = 1e-9  # relative slack so that 1.0 / 0.1 counts as 10 substeps, not 11


def _ceil_div(x: float, h: float) -> int:
    return max(0, math.ceil(x / h - _EPS)) if x > 0 else 0


@config(static=("substep", "period"), derived_static=("n_hold", "n_new"))
class Timing:
    """Control-loop timing, seconds: plant substep, policy period, +-jitter half-width, latency.

    Ranges: substep in (0, period]; period > 0; jitter in [0, period); latency in
    [0, period - jitter] (an action always takes effect within its own tick).
    Data: jitter, latency; static: substep, period and the substep counts n_hold, n_new
    derived from them (timings with equal counts share one compiled program).
    """

    substep: float = 0.1
    period: float = DT
    jitter: float = 0.0
    latency: float = 0.0

    def __post_init__(self):
        check_positive("Timing", "period", self.period)
        check_range("Timing", "substep", self.substep, 0.0, self.period, closed=(False, True))
        check_range("Timing", "jitter", self.jitter, 0.0, self.period, closed=(True, False))
        check_range("Timing", "latency", self.latency, 0.0, self.period - self.jitter)
        # substeps with the previous action held / with the new action, per tick (static)
        self._derive("n_hold", _ceil_div(self.latency, self.substep))
        self._derive(
            "n_new", max(1, _ceil_div(self.period + self.jitter - self.latency, self.substep))
        )
        n = self.n_hold + self.n_new
        if n > MAX_SUBSTEPS:
            raise ValueError(
                f"Timing.substep = {self.substep:g} s is {n:,} plant substeps per tick of up to "
                f"{self.period + self.jitter:g} s, more than the {MAX_SUBSTEPS:,} a tick may take: "
                f"substep must be >= {(self.period + self.jitter) / (MAX_SUBSTEPS - 2):.3g} s"
            )

    def draw_duration(self, key, dtype=jnp.float64) -> jax.Array:
        """Tick duration T_k = period + jitter * U(-1, 1) -> () s (exactly period at jitter 0)."""
        if key is None:
            if isinstance(self.jitter, (int, float)) and self.jitter == 0.0:
                return jnp.asarray(self.period, dtype)
            raise ValueError("Timing.jitter may be > 0: step needs a PRNG key every tick")
        w = jax.random.uniform(key, (), dtype, minval=-1.0, maxval=1.0)
        return jnp.asarray(self.period, dtype) + self.jitter * w


def timed_tick(timing: Timing, advance, state, u_held, u_new, key):
    """One policy tick: hold u_held for the latency, then u_new until the tick ends.

    advance(state, thrust, h, nsteps) -> state propagates under constant thrust.
    -> (state, duration (), s).
    """
    duration = timing.draw_duration(key)
    if timing.n_hold > 0:
        state = advance(state, u_held, timing.latency / timing.n_hold, timing.n_hold)
    state = advance(state, u_new, (duration - timing.latency) / timing.n_new, timing.n_new)
    return state, duration
