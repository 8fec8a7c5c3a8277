"""Simple nominal waypoint controllers (stand-in policies for closed-loop tests and runs).

Hill frame, SI units; arrays carry any leading batch shape (..., 6) / (..., 3).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from jaxsat.constants import DEPUTY_MASS, F_C, N_DEFAULT
from jaxsat.dynamics.cw import cw_drift
from jaxsat.validation import check_positive

__all__ = ["WaypointPD"]


@dataclasses.dataclass(frozen=True)
class WaypointPD:
    """Go-to-waypoint velocity controller with per-axis thrust clip.

    v_cmd = k_p (goal - r), saturated in norm at v_max (m/s); thrust = clip(m (k_v (v_cmd - v)
    - f(x)), -f_c, f_c) per axis (N), with the CW drift f cancelled when drift_ff. k_p (1/s)
    is the position gain, k_v (1/s) the velocity gain. It flies straight at the goal, so the
    SPEC Exp-2 standoff drives it through the chief and the other deputy.
    """

    k_p: float = 0.05
    k_v: float = 1.0
    v_max: float = 7.0
    f_c: float = F_C
    mass: float = DEPUTY_MASS
    n: float = N_DEFAULT
    drift_ff: bool = True

    def __post_init__(self):
        for name in ("k_p", "k_v", "v_max", "f_c", "mass"):
            check_positive("WaypointPD", name, getattr(self, name))
        check_positive("WaypointPD", "n", self.n, allow_zero=True)

    def __call__(self, rel, goal):
        """(rel (..., 6) Hill state, goal (..., 3) m) -> thrust (..., 3) N in the box."""
        v_cmd = self.k_p * (goal - rel[..., :3])
        speed = jnp.linalg.norm(v_cmd, axis=-1, keepdims=True)
        v_cmd = v_cmd * jnp.minimum(1.0, self.v_max / jnp.maximum(speed, 1e-12))
        a_cmd = self.k_v * (v_cmd - rel[..., 3:])
        if self.drift_ff:
            a_cmd = a_cmd - cw_drift(rel, self.n)
        return jnp.clip(self.mass * a_cmd, -self.f_c, self.f_c)
