"""The RTA presets fitted to a plant: the robust filter takes the plant's control timing and a
bound on what its CW model does not see (docs/rta.md).

    params = rta_params(plant, "robust")     # RTAParams for that plant
    period, latency, jitter = plant_timing(plant)
"""

from __future__ import annotations

from jaxsat.plants.cps import CPSPlant
from jaxsat.rta.barriers import RTAParams

__all__ = ["D_MAX_LAB", "D_MAX_SPACE", "R_MARGIN_LAB", "plant_timing", "rta_params"]

#: Bound on the accelerations the robust filter's CW model does not see on the CW and SIM
#: plants, m/s^2: the change of the CW drift over one held interval (2n |a| tau + 3n^2 |v|
#: tau <= 4.3e-3 at |a| <= sqrt(3) m/s^2, tau = 1.1 s) plus J2 and nonlinear-CW terms
#: (< 1e-5 within 1.5 km); docs/rta.md.
D_MAX_SPACE = 5e-3
#: The emulated lab's share (CPS plant, state feedback): an acceleration bound, m/s^2, and a
#: distance margin, m, for the state jumps the lab feeds back every tick (measured by
#: ``scripts/cps_disturbance.py``: at the 99.9th percentile velocity jumps of 3.2 m/s and
#: position jumps of 2.9 m, gusts dominating). The margin covers one such jump's effect:
#: 2.9 m + 3.2 m/s x 1.1 s held + 3.2^2 / (2 x 0.75 m/s^2) braking = 13.2 m -> 15 m
#: (docs/rta.md, "CPS").
D_MAX_LAB = 0.2
R_MARGIN_LAB = 15.0


def plant_timing(plant) -> tuple[float, float, float]:
    """(period, latency, jitter) s of a plant's control timing (the first ``timing`` along
    its ``inner`` chain; a plant without one is synchronous: (dt, 0, 0))."""
    p = plant
    while p is not None:
        t = getattr(p, "timing", None)
        if t is not None:
            return float(t.period), float(t.latency), float(t.jitter)
        p = getattr(p, "inner", None)
    return float(plant.dt), 0.0, 0.0


def rta_params(plant, preset: str = "default", **params):
    """RTAParams of a preset (``pure``, ``default``, ``robust``) for a plant: the robust one
    takes the plant's period, latency and jitter and its model-error bound d_max (unless
    given in params); the others ignore the plant."""
    if preset == "robust" and plant is not None:
        dt, latency, jitter = plant_timing(plant)
        lab = isinstance(plant, CPSPlant) and plant.coupling == "state_feedback"
        auto = dict(dt=dt, latency=latency, jitter=jitter)
        auto["d_max"] = D_MAX_SPACE + (D_MAX_LAB if lab else 0.0)
        if lab:
            auto["r_margin"] = R_MARGIN_LAB
        params = {**auto, **params}
    return RTAParams.preset(preset, **params)
