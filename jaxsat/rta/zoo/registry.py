"""The zoo's one registry: a name -> a filter built from keyword parameters.

    filt = make("docking3d-explicit-optimization", v0=0.2)
    u, info = filt(state (..., 6), u_des (..., 3), step_size=1.0)

Names follow run-time-assurance 1.18.6's zoo classes (zoo/cwh/docking_3d.py, docking_2d.py):
"docking3d-explicit-switching" (Docking3dExplicitSwitchingRTA), "docking3d-implicit-switching"
(Docking3dImplicitSwitchingRTA), "docking3d-explicit-optimization"
(Docking3dExplicitOptimizationRTA), "docking3d-implicit-optimization"
(Docking3dImplicitOptimizationRTA), "docking2d-explicit-optimization"
(Docking2dExplicitOptimizationRTA, states (..., 4), controls (..., 2)), "inspection1v1"
(Inspection1v1RTA: explicit ASIF over jaxsat.rta.zoo.inspection's eight constraints, states
(..., 8) with the Sun angle and used delta-v), "lincs" (the paper's filter, jaxsat.rta.RTAFilter
with preset "pure", "default" or "robust", agents jointly: states (..., A, 6)),
"docking3d-latched-switching" (the explicit Simplex latched for latch_time s, default 5;
rta/simplex.py:69-91; stateful: init/step), "docking3d-delta-v-switching" (the switching
delta-v budget, SwitchingDeltaVLimitRTA, inspection_1v1.py:625-737: delta_v_limit 20 m/s,
n_steps 500; stateful), "multi-docking3d-explicit-optimization" (the docking set plus
deputy-deputy collision and PSM per pair, one ASIF per deputy: states (..., A, 6) with
A = num_deputies, default 2, deputy_radius 0.25 m: the multi-docking task's 0.5 m collision
distance; r_max 10 km in the braking bound), "multi-docking3d-joint-optimization" (the same
rows in one QP over all deputies' thrusts: a pair row acts on both). The docking defaults
are the peer's: m 12 kg, n 0.001027 rad/s (safe_autonomy_simulation
sims/spacecraft/defaults.py:8-9), v0 0.2 m/s, v1_coef 4 (3D) / 2 (2D), v0_distance 0 m, axis
speed limits 10 m/s, control bounds +-1 N, backup window 5 s (docking_3d.py:223-239, 326-343,
427-441, 528-545). Adding a filter is one entry here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from jaxsat.constants import N_DEFAULT, RTA_PRESET_NAMES, RTA_SETTINGS
from jaxsat.rta.barriers import RTA_PRESETS, RTAParams
from jaxsat.rta.zoo.backup import CWHSystem, StopLQR
from jaxsat.rta.zoo.constraints import docking_constraints
from jaxsat.rta.zoo.explicit import ExplicitASIF, ExplicitSimplex
from jaxsat.rta.zoo.implicit import ImplicitASIF, ImplicitSimplex
from jaxsat.rta.zoo.inspection import InspectionSystem, inspection_constraints
from jaxsat.rta.zoo.latched import DeltaVSwitching, Latched
from jaxsat.rta.zoo.lincs import LincsFilter
from jaxsat.rta.zoo.multiagent import (
    JointMultiAgentASIF,
    MultiAgentFilter,
    MultiDeputySystem,
    deputy_constraints,
)

__all__ = [
    "closed_loop_names",
    "RTA_PRESET_NAMES",
    "RTA_SETTINGS",
    "is_zoo_filter",
    "make",
    "names",
    "parameters",
    "rta_setting",
]

_DOCKING = {
    "m": 12.0,
    "n": 0.001027,
    "v0": 0.2,
    "v1_coef": None,
    "v0_distance": 0.0,
    "x_vel_limit": 10.0,
    "y_vel_limit": 10.0,
    "z_vel_limit": 10.0,
    "u_max": 1.0,
}
_ASIF = {"epsilon": 1e-2, "gamma": 1e12, "qp_iters": 50}
_WINDOW = {"backup_window": 5.0}


def _docking(dim: int, kind: type, p: dict):
    system = CWHSystem(dim, p["m"], p["n"])
    cons = docking_constraints(
        dim,
        n=p["n"],
        v0=p["v0"],
        v1_coef=p["v1_coef"],
        v0_distance=p["v0_distance"],
        x_vel_limit=p["x_vel_limit"],
        y_vel_limit=p["y_vel_limit"],
        z_vel_limit=p["z_vel_limit"],
    )
    kw = {"u_max": float(p["u_max"])}
    if kind in (ExplicitASIF, ImplicitASIF):
        kw.update(epsilon=float(p["epsilon"]), gamma=float(p["gamma"]), qp_iters=p["qp_iters"])
    if kind in (ExplicitSimplex, ImplicitSimplex, ImplicitASIF):
        kw["backup"] = StopLQR(system)
    if kind in (ImplicitSimplex, ImplicitASIF):
        kw["window"] = float(p["backup_window"])
    return kind(system, cons, **kw)


_INSPECTION = {
    "m": 12.0,
    "n": 0.001027,
    "chief_radius": 5.0,
    "deputy_radius": 5.0,
    "v0": 0.2,
    "v1_coef": 2.0,
    "r_max": 1000.0,
    "fov": 60.0 * math.pi / 180.0,
    "vel_limit": 1.0,
    "u_max": 1.0,
}


def _inspection(p: dict):
    system = InspectionSystem(CWHSystem(3, p["m"], p["n"]))
    keys = ("m", "n", "chief_radius", "deputy_radius", "v0", "v1_coef", "r_max", "fov")
    cons = inspection_constraints(
        **{k: p[k] for k in keys}, vel_limit=p["vel_limit"], u_max=p["u_max"]
    )
    return ExplicitASIF(
        system,
        cons,
        u_max=float(p["u_max"]),
        epsilon=float(p["epsilon"]),
        gamma=float(p["gamma"]),
        qp_iters=p["qp_iters"],
    )


_MULTI = {"num_deputies": 2, "deputy_radius": 0.25, "r_max": 10000.0, "psm_steps": 100}


def _multi_docking(p: dict, joint: bool = False):
    """The docking set on each deputy plus deputy_collision_j / deputy_PSM_j (multiagent.py);
    a_max = u_max/m - 3 n^2 r_max - 2 n vmax, vmax = min(the largest axis speed limit,
    v0 + v1 r_max), the peer's braking bound (inspection_3d.py:111-115)."""
    single = _docking(3, ExplicitASIF, p)
    n, m = p["n"], p["m"]
    v1 = (4.0 if p["v1_coef"] is None else p["v1_coef"]) * n
    vlim = max(p["x_vel_limit"], p["y_vel_limit"], p["z_vel_limit"])
    vmax = min(vlim, p["v0"] + v1 * p["r_max"])
    a_max = p["u_max"] / m - 3 * n**2 * p["r_max"] - 2 * n * vmax
    if not a_max > 0:
        raise ValueError(
            "make('multi-docking3d-*'): the braking acceleration a_max = "
            f"{a_max:g} m/s^2 must be > 0 (raise u_max or lower r_max)"
        )
    A = p["num_deputies"]
    if joint:  # one row per pair on [x_i, x_j]: the pair constraints of two deputies
        pair = deputy_constraints(
            2, radius=2.0 * p["deputy_radius"], a_max=a_max, n=n, psm_steps=p["psm_steps"]
        )
        return JointMultiAgentASIF(
            single.system,
            A,
            single.constraints,
            pair,
            u_max=float(p["u_max"]),
            epsilon=float(p["epsilon"]),
            gamma=float(p["gamma"]),
            qp_iters=p["qp_iters"],
        )
    pair = deputy_constraints(
        A, radius=2.0 * p["deputy_radius"], a_max=a_max, n=n, psm_steps=p["psm_steps"]
    )
    asif = dataclasses.replace(
        single,
        system=MultiDeputySystem(single.system, A),
        constraints=(*single.constraints, *pair),
    )
    return MultiAgentFilter(asif)


# name -> (builder(params), default params)
_ZOO: dict[str, tuple[Callable, dict]] = {
    "docking3d-explicit-switching": (lambda p: _docking(3, ExplicitSimplex, p), _DOCKING),
    "docking3d-implicit-switching": (
        lambda p: _docking(3, ImplicitSimplex, p),
        {**_DOCKING, **_WINDOW},
    ),
    "docking3d-explicit-optimization": (
        lambda p: _docking(3, ExplicitASIF, p),
        {**_DOCKING, **_ASIF},
    ),
    "docking3d-implicit-optimization": (
        lambda p: _docking(3, ImplicitASIF, p),
        {**_DOCKING, **_ASIF, **_WINDOW},
    ),
    "docking2d-explicit-optimization": (
        lambda p: _docking(2, ExplicitASIF, p),
        {**_DOCKING, **_ASIF},
    ),
    "docking3d-latched-switching": (
        lambda p: Latched(_docking(3, ExplicitSimplex, p), p["latch_time"]),
        {**_DOCKING, "latch_time": 5.0},
    ),
    "docking3d-delta-v-switching": (
        lambda p: DeltaVSwitching(
            CWHSystem(3, p["m"], p["n"]),
            StopLQR(CWHSystem(3, p["m"], p["n"])),
            limit=float(p["delta_v_limit"]),
            n_steps=p["n_steps"],
            u_max=float(p["u_max"]),
        ),
        {"m": 12.0, "n": 0.001027, "u_max": 1.0, "delta_v_limit": 20.0, "n_steps": 500},
    ),
    "multi-docking3d-explicit-optimization": (_multi_docking, {**_DOCKING, **_ASIF, **_MULTI}),
    "multi-docking3d-joint-optimization": (
        lambda p: _multi_docking(p, joint=True),
        {**_DOCKING, **_ASIF, **_MULTI},
    ),
    "inspection1v1": (_inspection, {**_INSPECTION, **_ASIF}),
    "lincs": (
        lambda p: LincsFilter(RTAParams.preset(p["preset"]), float(p["n"])),
        {"preset": "default", "n": N_DEFAULT},
    ),
}


def names() -> tuple[str, ...]:
    """The registered filter names."""
    return tuple(_ZOO)


#: integer parameters and their ranges; parameters that may be 0
_INTS = {
    "qp_iters": (1, 200),
    "num_deputies": (2, 64),
    "psm_steps": (1, 10_000),
    "n_steps": (0, 100_000),
}
_NONNEG = ("v0", "v0_distance", "latch_time")


def _check_number(name: str, key: str, v) -> None:
    if key == "preset":
        if v not in RTA_PRESETS:
            raise ValueError(f"make({name!r}): preset must be one of {RTA_PRESETS}, got {v!r}")
        return
    if key in _INTS:
        lo, hi = _INTS[key]
        if not (isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi):
            raise ValueError(f"make({name!r}): {key} must be an int in [{lo}, {hi}], got {v!r}")
        return
    if v is None and key == "v1_coef":
        return
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) < 1e30
    lower_ok = v >= 0 if ok and key in _NONNEG else ok and v > 0
    if not (ok and lower_ok):
        bound = ">= 0" if key in _NONNEG else "> 0"
        raise ValueError(f"make({name!r}): {key} must be a finite number {bound}, got {v!r}")


def make(name: str, **params):
    """The filter ``name`` with ``params`` over its defaults (see the module docstring)."""
    if name not in _ZOO:
        raise ValueError(f"unknown zoo filter {name!r}; known: {', '.join(_ZOO)}")
    build, defaults = _ZOO[name]
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise ValueError(
            f"make({name!r}): unknown parameter(s) {unknown}; allowed: {sorted(defaults)}"
        )
    p = {**defaults, **params}
    for k, v in p.items():
        _check_number(name, k, v)
    return build(p)


def parameters(name: str) -> tuple[str, ...]:
    """The keyword parameters ``make(name, ...)`` takes."""
    if name not in _ZOO:
        raise ValueError(f"unknown zoo filter {name!r}; known: {', '.join(_ZOO)}")
    return tuple(sorted(_ZOO[name][1]))


def is_zoo_filter(value) -> bool:
    """``value`` names a zoo filter (``names()``)."""
    return isinstance(value, str) and value in _ZOO


def rta_setting(value, what: str = "--rta") -> str:
    """A command's RTA value checked: "off", a preset of the paper's filter (pure, default,
    robust; ``jaxsat.constants.RTA_SETTINGS``) or a zoo filter name -> value. ValueError, one
    line naming ``what`` and every allowed value, otherwise. (The one parser of --rta values
    for every command: evaluate, sweeps, rare events, training.)"""
    if isinstance(value, str) and (value in RTA_SETTINGS or value in _ZOO):
        return value
    raise ValueError(
        f"{what} must be off, a preset ({', '.join(RTA_PRESET_NAMES)}) or a zoo filter "
        f"({', '.join(_ZOO)}), got {value!r}"
    )


#: Zoo filters that keep a state across steps (init/step) or filter other states than 3D Hill
#: states (..., 6): not closed-loop RTAs of the waypoint loop (``zoo_rta``).
_STATEFUL = ("docking3d-latched-switching", "docking3d-delta-v-switching")
_NOT_HILL6 = ("docking2d-explicit-optimization", "inspection1v1")


def closed_loop_names() -> tuple[str, ...]:
    """The zoo filters the waypoint closed loop takes (``ZooRTA``): stateless, (A, 6) states."""
    return tuple(k for k in _ZOO if k not in _STATEFUL + _NOT_HILL6)
