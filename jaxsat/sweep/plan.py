"""Plans: every run of a design as data (plant, filter, task), grouped into compiled programs.

Each design point gets its scenario (geometry), its plant (the registry preset with the plant
factors applied) and its RTA filter (RTAParams with the RTA factors), all validated on the
host. Runs whose (plant, filter, task) pytrees have the same structure share one program: the
structure is the pytree definition (static fields, counts), so a factor that is data never
splits a group. Within a group, a leaf equal in every run is passed once; a leaf that varies is
a per-run input (``Group.leaves``).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any

import jax
import numpy as np

from jaxsat.experiment import make_plant, scenario_task
from jaxsat.loop import horizon_steps
from jaxsat.params import replace
from jaxsat.plants.registry import make_plant as make_preset
from jaxsat.rta import RTAFilter, RTAParams
from jaxsat.rta.presets import rta_params
from jaxsat.rta.zoo import is_zoo_filter, zoo_rta
from jaxsat.scenarios import AgentSpec, Scenario
from jaxsat.sweep.design import SweepDesign, expand
from jaxsat.sweep.factors import FACTORS, Factor, plant_path

_GEOMETRY_DEFAULTS = {
    "waypoint_scale": 1.0,
    "start_offset_x": 0.0,
    "start_offset_y": 0.0,
    "start_offset_z": 0.0,
}


def _applies(f: Factor, plant, rta: bool) -> bool:
    """Whether factor f acts on a run with this plant (object) and RTA setting."""
    if f.target == "rta":
        return rta
    if f.target == "plant":
        return plant_path(f, plant) is not None
    return True


@dataclasses.dataclass
class Group:
    """Runs sharing one compiled program.

    treedef: structure of the per-run ``(plant, rta, task)`` pytree; const: its leaves that are
    equal in every run of the group (None where they vary); table: for the varying leaves, the
    values of each distinct variant stacked (U, ...) (None where constant); variant (R,) the
    variant of each run; run_ids (R,) ascending; num_steps the static loop length.
    """

    key: tuple
    scenario: Scenario
    run_ids: np.ndarray
    variant: np.ndarray
    treedef: Any
    const: tuple
    table: tuple
    num_steps: int

    @property
    def n_steps(self) -> int:
        return self.num_steps

    @property
    def batched_mask(self) -> tuple[bool, ...]:
        return tuple(t is not None for t in self.table)

    def run(self, i: int):
        """(plant, rta filter or None, WaypointTask) of the run at position i of the group."""
        v = self.variant[i]
        leaves = [c if t is None else t[v] for c, t in zip(self.const, self.table, strict=True)]
        return jax.tree.unflatten(self.treedef, leaves)

    def leaves(self, idx: np.ndarray) -> list[np.ndarray]:
        """The varying leaves of the runs at positions idx of the group, stacked (len(idx), ...)."""
        v = self.variant[idx]
        return [t[v] for t in self.table if t is not None]


def _wrap(factor_names, err: ValueError, values: dict):
    shown = ", ".join(f"{k} = {values[k]!r}" for k in factor_names if k in values)
    return ValueError(f"sweep factor(s) {shown}: {err}")


def _geometry(base: Scenario, vals: dict, names) -> Scenario:
    scale, dx, dy, dz = (vals.get(k, d) for k, d in _GEOMETRY_DEFAULTS.items())
    acc = vals.get("acceptance_radius", base.acceptance_radius)
    tmo = vals.get("waypoint_timeout", base.waypoint_timeout)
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
        return base.replace(agents=agents, acceptance_radius=acc, waypoint_timeout=tmo)
    except ValueError as e:
        gnames = [k for k in names if FACTORS[k].target in ("geometry",) or k == "waypoint_timeout"]
        raise _wrap(gnames, e, vals) from None


def _plant(scen: Scenario, live: dict):
    """The scenario's registry preset with the plant factors in `live` applied (validated)."""
    plant = make_plant(scen)
    try:
        for k, v in live.items():
            plant = replace(plant, plant_path(FACTORS[k], plant), v)
        return plant
    except ValueError as e:
        raise _wrap(list(live), e, live) from None


def _filter(live: dict, plant, preset: str, agents: int):
    """The run's filter: the preset (factor ``rta_preset``, else the sweep's) with the RTA
    factors' values; the robust preset is fitted to the run's plant (``rta_params``). A zoo
    filter name: that filter on the run's plant (``zoo_rta``; RTAParams factors refused)."""

    kw = {
        FACTORS[k].attr: v
        for k, v in live.items()
        if FACTORS[k].target == "rta" and k != "rta_preset"
    }
    preset = live.get("rta_preset", preset)
    if is_zoo_filter(preset):
        try:
            if kw:
                raise ValueError(
                    f"factors {sorted(kw)} set the paper's filter's fields; rta_preset "
                    f"{preset!r} is an RTA zoo filter with its own parameters"
                )
            return zoo_rta(
                preset, mass=float(plant.mass), n=float(plant.n), dt=float(plant.dt), agents=agents
            )
        except ValueError as e:
            raise _wrap(list(kw) + ["rta_preset"], e, live) from None
    try:
        return RTAFilter(rta_params(plant, preset, **kw))
    except ValueError as e:
        raise _wrap(list(kw) + ["rta_preset"], e, live) from None


_PLANT_TARGETS = ("plant",)


class _Objects:
    """The validated objects of a design's points, each built once per distinct value set."""

    def __init__(self, design: SweepDesign, rta_preset: str = "default"):
        self.design = design
        self.rta_preset = rta_preset
        self.cache: dict[tuple, Any] = {}

    def _get(self, key, make):
        if key not in self.cache:
            self.cache[key] = make()
        return self.cache[key]

    def _pick(self, live, targets):
        names = self.design.factor_names
        return tuple((k, live[k]) for k in names if k in live and FACTORS[k].target in targets)

    def _check_unapplied(self, vals: dict, live: dict):
        """Values of factors that do not act on this run (a timing factor on the CW plant, an
        RTA factor with the RTA off) are validated all the same: each class built from its
        defaults with the point's values of that class (the RTA: its preset's)."""

        groups: dict = {}
        for k, v in vals.items():
            f = FACTORS[k]
            if k in live or f.target not in ("plant", "rta") or k == "rta_preset":
                continue
            groups.setdefault(f.cls or RTAParams, {})[f.attr] = v
        preset = vals.get("rta_preset", self.rta_preset)
        preset = "default" if is_zoo_filter(preset) else preset  # fields checked as the paper's
        for cls, kw in groups.items():
            key = ("unapplied", cls, preset, tuple(sorted(kw.items())))
            if key in self.cache:
                continue
            try:
                cls.preset(preset, **kw) if cls is RTAParams else cls(**kw)
            except ValueError as e:
                names = [k for k in vals if FACTORS[k].attr in kw and k not in live]
                raise _wrap(names, e, vals) from None
            self.cache[key] = True

    def point(self, vals: dict):
        """-> (group label, scenario, (plant, rta filter or None, task)) of one design point."""
        exp = vals.get("experiment")
        base = self._get(("base", exp), lambda: self.design.base_scenario(exp))
        kind = vals.get("plant", base.plant)
        rta_on = vals.get("rta", base.rta)
        preset = self._get(("preset", kind), lambda: make_preset(kind))
        live = {k: v for k, v in vals.items() if _applies(FACTORS[k], preset, rta_on)}
        if len(live) < len(vals):
            self._check_unapplied(vals, live)
        skey = ("scen", exp, kind, rta_on) + self._pick(live, ("geometry", "scenario"))

        def scen_make():
            try:
                s = base.replace(plant=kind, rta=rta_on)
            except ValueError as e:
                raise _wrap(["plant", "rta"], e, live) from None
            return _geometry(s, live, self.design.factor_names)

        scen = self._get(skey, scen_make)
        pkey = ("plant", exp, kind) + self._pick(live, _PLANT_TARGETS)
        plant_vals = dict(self._pick(live, _PLANT_TARGETS))
        plant = self._get(pkey, lambda: _plant(scen, plant_vals))
        filt = None
        if rta_on:
            rkey = ("rta",) + self._pick(live, ("rta",)) + pkey  # robust: fitted to the plant
            filt = self._get(rkey, lambda: _filter(live, plant, self.rta_preset, scen.n_agents))
        task = self._get(("task",) + skey[1:], lambda: scenario_task(scen))
        return (exp, kind, rta_on), scen, (plant, filt, task)


def plan(
    design: SweepDesign, points: dict | None = None, *, rta_preset: str = "default"
) -> list[Group]:
    """Validate every design point and group the runs into programs (in run-id order).

    points: explicit design points {factor: values (n_points,)} in place of the design's own
    expansion (the rare-event engine's samples); the design's factor names and n_points.
    rta_preset: the filter preset of runs whose design point sets no ``rta_preset``."""
    pts = expand(design) if points is None else points
    names = design.factor_names
    R = design.replicates
    objects = _Objects(design, rta_preset)
    groups: dict[Any, dict] = {}
    t_last = time.monotonic()
    for p in range(design.n_points):
        if time.monotonic() - t_last > 10.0:  # large designs: say how far validation is
            t_last = time.monotonic()
            print(f"planning: {p:,}/{design.n_points:,} design points validated", file=sys.stderr)
        label, scen, obj = objects.point({k: pts[k][p] for k in names})
        leaves, treedef = jax.tree.flatten(obj)
        g = groups.setdefault(
            treedef, {"points": [], "objs": [], "ids": {}, "scen": scen, "key": label}
        )
        oid = tuple(id(o) for o in obj)
        if oid not in g["ids"]:
            g["ids"][oid] = len(g["objs"])
            g["objs"].append((leaves, scen))
        g["points"].append((p, g["ids"][oid]))

    out = []
    for treedef, g in groups.items():
        per_leaf = list(zip(*[o[0] for o in g["objs"]], strict=True))
        const, table = [], []
        for vals in per_leaf:
            arrs = [np.asarray(v) for v in vals]
            if all(a.shape == arrs[0].shape and np.array_equal(a, arrs[0]) for a in arrs[1:]):
                const.append(arrs[0])
                table.append(None)
            else:
                const.append(None)
                table.append(np.stack(arrs))
        points = np.asarray([q for q, _ in g["points"]], np.int64)
        var = np.asarray([v for _, v in g["points"]], np.int64)
        run_ids = (points[:, None] * R + np.arange(R)[None, :]).reshape(-1)
        horizon = max(s.horizon_s for _, s in g["objs"])
        plant0 = jax.tree.unflatten(
            treedef, [c if c is not None else t[0] for c, t in zip(const, table, strict=True)]
        )[0]
        out.append(
            Group(
                key=g["key"],
                scenario=g["scen"],
                run_ids=run_ids,
                variant=np.repeat(var, R),
                treedef=treedef,
                const=tuple(const),
                table=tuple(table),
                num_steps=horizon_steps(horizon, plant0.dt),
            )
        )
    out.sort(key=lambda g: int(g.run_ids[0]))
    return out
