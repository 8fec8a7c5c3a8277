"""Plans: the runs of a design grouped into compiled programs, with each group's plant."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxsat.experiment import make_filter, make_plant
from jaxsat.scenarios import AgentSpec, Scenario
from jaxsat.sweep.design import FACTORS, Factor, SweepDesign, expand

_GEOMETRY_DEFAULTS = {
    "waypoint_scale": 1.0,
    "start_offset_x": 0.0,
    "start_offset_y": 0.0,
    "start_offset_z": 0.0,
}


def _applies(f: Factor, plant: str, rta: bool) -> bool:
    """Whether factor f acts on a run with this plant and RTA setting."""
    if f.target == "rta":
        return rta
    if f.target == "timing":
        return plant in ("sim", "cps")
    if f.target == "cps":
        return plant == "cps"
    return True


@dataclasses.dataclass
class Group:
    """Runs sharing one compiled program: static settings + per-run arrays."""

    key: tuple
    scenario: Scenario
    plant: Any
    rta: Any
    rta_names: tuple[str, ...]
    run_ids: np.ndarray  # (R,) int64, ascending
    start: np.ndarray  # (R, A, 3)
    wps: np.ndarray  # (R, A, W, 3)
    acc: np.ndarray  # (R,)
    rta_vals: np.ndarray  # (R, len(rta_names))

    @property
    def n_steps(self) -> int:
        return int(math.ceil(self.scenario.horizon_s / self.plant.dt * 1.25)) + 10


def _wrap(factor_names, err: ValueError, values: dict):
    shown = ", ".join(f"{k} = {values[k]!r}" for k in factor_names if k in values)
    return ValueError(f"sweep factor(s) {shown}: {err}")


def _build_plant(scenario: Scenario, vals: dict):
    """The plant of a group, timing and lab noise from the factor values."""
    from jaxsat.dynamics.quadrotor import GustParams, MocapParams
    from jaxsat.plants.j2 import J2Plant
    from jaxsat.plants.timing import Timing

    if scenario.plant == "cw":
        return make_plant(scenario)
    t_kw = {k: vals[k] for k in ("substep", "jitter", "latency") if k in vals}
    try:
        timing = Timing(**t_kw)
    except ValueError as e:
        raise _wrap(t_kw, e, vals) from None
    if scenario.plant == "sim":
        return make_plant(scenario, timing=timing)
    g_kw = {
        FACTORS[k].attr: vals[k] for k in ("gust_sigma_h", "gust_sigma_v", "gust_tau") if k in vals
    }
    m_kw = {FACTORS[k].attr: vals[k] for k in ("mocap_noise_std", "mocap_latency") if k in vals}
    cps_names = [k for k in vals if FACTORS[k].target == "cps"]
    try:
        return make_plant(
            scenario,
            inner=J2Plant(timing=timing),
            gust=GustParams(**g_kw),
            mocap=MocapParams(**m_kw),
        )
    except ValueError as e:
        raise _wrap(cps_names + list(t_kw), e, vals) from None


def plan(design: SweepDesign) -> list[Group]:
    """Validate every design point and group the runs into programs (in run-id order)."""
    from jaxsat.rta import RTAParams

    pts = expand(design)
    names = design.factor_names
    R = design.replicates
    n_pts = design.n_points
    groups: dict[tuple, dict] = {}
    scen_cache: dict[tuple, Scenario] = {}
    rta_checked: set = set()
    for p in range(n_pts):
        vals = {k: pts[k][p] for k in names}
        exp = vals.get("experiment")
        base = design.base_scenario(exp) if exp is not None else design.base_scenario()
        plant = vals.get("plant", base.plant)
        rta = vals.get("rta", base.rta)
        live = {k: v for k, v in vals.items() if _applies(FACTORS[k], plant, rta)}
        static = tuple((k, live[k]) for k in names if k in live and not FACTORS[k].batched)
        gkey = (exp, plant, rta) + static
        if rta:
            rkey = tuple((k, live[k]) for k in names if k in live and FACTORS[k].target == "rta")
            if rkey not in rta_checked:
                try:
                    RTAParams(**{FACTORS[k].attr: v for k, v in rkey})
                except ValueError as e:
                    raise _wrap([k for k, _ in rkey], e, vals) from None
                rta_checked.add(rkey)
        geo = tuple(vals.get(k, d) for k, d in _GEOMETRY_DEFAULTS.items()) + (
            vals.get("acceptance_radius", base.acceptance_radius),
        )
        skey = (exp,) + geo
        if skey not in scen_cache:
            scale, dx, dy, dz, acc = geo
            off = np.array([dx, dy, dz])
            try:
                if scale <= 0:
                    raise ValueError(f"waypoint_scale must be > 0, got {scale!r}")
                agents = tuple(
                    AgentSpec(
                        tuple(np.asarray(a.start) + off),
                        tuple(tuple(np.asarray(w) * scale) for w in a.waypoints),
                        a.emulated,
                    )
                    for a in base.agents
                )
                scen_cache[skey] = base.replace(agents=agents, acceptance_radius=acc)
            except ValueError as e:
                gnames = [k for k in names if FACTORS[k].target == "geometry"]
                raise _wrap(gnames, e, vals) from None
        g = groups.setdefault(gkey, {"points": [], "scen": [], "live": live, "base": base})
        g["points"].append(p)
        g["scen"].append(scen_cache[skey])

    out = []
    for gkey, g in groups.items():
        live, base = g["live"], g["base"]
        plant_kind, rta_on = gkey[1], gkey[2]
        kw = {}
        if "waypoint_timeout" in live:
            kw["waypoint_timeout"] = live["waypoint_timeout"]
        try:
            scen = base.replace(plant=plant_kind, rta=rta_on, **kw)
        except ValueError as e:
            raise _wrap(["plant", "rta", "waypoint_timeout"], e, live) from None
        plant = _build_plant(scen, live)
        rta_names = tuple(k for k in names if FACTORS[k].target == "rta" and FACTORS[k].batched)
        rta_filter = None
        if rta_on:
            static_rta = {
                FACTORS[k].attr: live[k]
                for k in names
                if k in live and FACTORS[k].target == "rta" and not FACTORS[k].batched
            }
            rta_filter = make_filter(scen, **static_rta)
        else:
            rta_names = ()
        points = np.asarray(g["points"], np.int64)
        run_ids = (points[:, None] * R + np.arange(R)[None, :]).reshape(-1)
        arrs = [s.arrays() for s in g["scen"]]
        rep = lambda x: np.repeat(np.stack(x), R, axis=0)  # noqa: E731
        rv = [[pts[k][p] for k in rta_names] for p in g["points"]]
        out.append(
            Group(
                key=gkey,
                scenario=scen,
                plant=plant,
                rta=rta_filter,
                rta_names=rta_names,
                run_ids=run_ids,
                start=rep([a["start"] for a in arrs]),
                wps=rep([a["waypoints"] for a in arrs]),
                acc=rep([s.acceptance_radius for s in g["scen"]]).astype(np.float64),
                rta_vals=rep(np.asarray(rv, np.float64).reshape(len(points), len(rta_names))),
            )
        )
    return out
