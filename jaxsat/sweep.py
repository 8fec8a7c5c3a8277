"""Monte Carlo factor sweeps: a design file -> batched array programs -> one table row per run.

    python evaluate.py sweep examples/sweep_exp3.toml [--out results/x.parquet] [--chunk N]

    design = load_design("examples/sweep_exp3.toml")
    table = run_sweep(design, jaxsat.load_policy(), "results/exp3.parquet")   # pyarrow.Table

A design (TOML, YAML or JSON; format in docs/sweeps.md) names a base scenario, a seed, the
replicates per design point, a grid (full factorial) or random design, and factors with their
levels. Every run has a deterministic id ``point * replicates + replicate`` and its own PRNG key
``fold_in(PRNGKey(seed), run_id)``, so results do not depend on chunking, on resuming or on the
number of devices.

Factors that change a program's structure (base experiment, plant, RTA on/off and its remedies,
plant timing, lab noise, waypoint timeout) group runs into separate compiled programs; geometry
(start offsets, waypoint scale, acceptance radius) and the RTA's numeric gains (r_c, v_c, a_c,
g0, g1, g2, gamma3, beta) are per-run array inputs of one program. A group's runs are cut into
fixed-size blocks (working memory is one block per device) and blocks into chunks (the unit of
progress and of writing); chunk blocks are split over every device (``jaxsat.sharding``).

Output: ``*.parquet`` is a directory of one Parquet file per chunk (``pyarrow.parquet.read_table``
reads it whole), ``*.csv`` one CSV file appended chunk by chunk; a manifest beside it records
the design. Re-running the same design into the same output skips every run already written:
after a kill the final table holds every run exactly once, bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.experiment import METRICS, RunConfig, make_filter, make_plant, scenario_program
from jaxsat.scenarios import EXPERIMENTS, PLANTS, AgentSpec, Scenario, load_scenario
from jaxsat.validation import read_mapping_file

__all__ = [
    "FACTORS",
    "Factor",
    "SweepDesign",
    "load_design",
    "expand",
    "plan",
    "run_sweep",
    "read_results",
    "summary_figure",
    "main",
]

MANIFEST_FORMAT = "jaxsat-sweep/1"
DEFAULT_BLOCK = 512  # runs per vmapped block (per device): bounds working memory
DEFAULT_CHUNK = 2048  # target runs per chunk (unit of progress and of writing)


# --- factors ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Factor:
    """A sweep factor: value kind, what it acts on, and whether it is a per-run array input."""

    name: str
    kind: str  # "float" | "int" | "bool" | "choice"
    target: str  # "scenario" | "rta" | "timing" | "cps" | "geometry"
    batched: bool  # per-run array input of one program; else groups runs into programs
    doc: str
    choices: tuple = ()
    field: str = ""  # the attribute set on the target object (default: name)

    @property
    def attr(self) -> str:
        return self.field or self.name


def _f(name, kind, target, batched, doc, choices=(), field=""):
    return Factor(name, kind, target, batched, doc, tuple(choices), field)


FACTORS: dict[str, Factor] = {
    f.name: f
    for f in (
        _f("experiment", "choice", "scenario", False, "base experiment", sorted(EXPERIMENTS)),
        _f("plant", "choice", "scenario", False, "plant kind", PLANTS),
        _f("rta", "bool", "scenario", False, "RTA filter on/off"),
        _f("waypoint_timeout", "float", "scenario", False, "s per waypoint task"),
        _f("roundabout", "bool", "rta", False, "RTA roundabout bias on/off"),
        _f("discrete_speed", "bool", "rta", False, "RTA discrete-time speed pass on/off"),
        _f("r_c", "float", "rta", True, "RTA collision radius, m"),
        _f("v_c", "float", "rta", True, "RTA speed limit, m/s"),
        _f("a_c", "float", "rta", True, "RTA acceleration limit, m/s^2"),
        _f("g0", "float", "rta", True, "collision HOCBF gain g0, 1/s"),
        _f("g1", "float", "rta", True, "collision HOCBF gain g1, 1/s"),
        _f("g2", "float", "rta", True, "speed CBF gain g2, 1/s"),
        _f("gamma3", "float", "rta", True, "QP slack penalty"),
        _f("beta", "float", "rta", True, "roundabout bias, N"),
        _f("substep", "float", "timing", False, "plant integration substep, s"),
        _f("jitter", "float", "timing", False, "policy period jitter half-width, s"),
        _f("latency", "float", "timing", False, "policy compute latency, s"),
        _f("gust_sigma_h", "float", "cps", False, "lab gust std, horizontal, m/s^2", (), "sigma_h"),
        _f("gust_sigma_v", "float", "cps", False, "lab gust std, vertical, m/s^2", (), "sigma_v"),
        _f("gust_tau", "float", "cps", False, "lab gust correlation time, s", (), "tau"),
        _f("mocap_noise_std", "float", "cps", False, "capture noise, m", (), "noise_std"),
        _f("mocap_latency", "float", "cps", False, "capture latency, s", (), "latency"),
        _f("waypoint_scale", "float", "geometry", True, "factor on every waypoint"),
        _f("start_offset_x", "float", "geometry", True, "added to every start x, m"),
        _f("start_offset_y", "float", "geometry", True, "added to every start y, m"),
        _f("start_offset_z", "float", "geometry", True, "added to every start z, m"),
        _f("acceptance_radius", "float", "geometry", True, "waypoint acceptance radius, m"),
    )
}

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


def _check_value(fname: str, f: Factor, v):
    """One level of factor f, type-checked -> python value."""
    where = f"sweep factor {fname!r}"
    if f.kind == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"{where}: level {v!r} is not true/false")
        return v
    if f.kind == "choice":
        if v not in f.choices:
            raise ValueError(f"{where}: level {v!r} is not one of {list(f.choices)}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: level {v!r} is not a number")
    if not math.isfinite(v):
        raise ValueError(f"{where}: level {v!r} is not finite")
    if f.kind == "int":
        if int(v) != v:
            raise ValueError(f"{where}: level {v!r} is not an integer")
        return int(v)
    return float(v)


@dataclasses.dataclass(frozen=True)
class Levels:
    """A factor's levels: explicit values, or a range [lo, hi] (num points for a grid)."""

    values: tuple = ()
    lo: float | None = None
    hi: float | None = None
    num: int | None = None
    log: bool = False

    def grid(self) -> tuple:
        if self.values:
            return self.values
        if self.log:
            return tuple(float(v) for v in np.geomspace(self.lo, self.hi, self.num))
        return tuple(float(v) for v in np.linspace(self.lo, self.hi, self.num))

    def sample(self, rng: np.random.Generator, n: int, kind: str) -> list:
        if self.values:
            return [self.values[i] for i in rng.integers(0, len(self.values), n)]
        if kind == "int":
            return [int(v) for v in rng.integers(int(self.lo), int(self.hi) + 1, n)]
        if self.log:
            return [float(v) for v in np.exp(rng.uniform(np.log(self.lo), np.log(self.hi), n))]
        return [float(v) for v in rng.uniform(self.lo, self.hi, n)]

    def to_json(self):
        if self.values:
            return list(self.values)
        d = {"min": self.lo, "max": self.hi, "log": self.log}
        if self.num is not None:
            d["num"] = self.num
        return d


def _parse_levels(name: str, spec, design_kind: str) -> Levels:
    if name not in FACTORS:
        raise ValueError(f"unknown sweep factor {name!r}; known factors: {', '.join(FACTORS)}")
    f = FACTORS[name]
    where = f"sweep factor {name!r}"
    if isinstance(spec, dict):
        bad = set(spec) - {"values", "min", "max", "num", "log"}
        if bad:
            raise ValueError(
                f"{where}: unknown key(s) {sorted(bad)}; a range is {{min, max, num, log}} "
                "or {values = [...]}"
            )
        if "values" in spec:
            if set(spec) - {"values"}:
                raise ValueError(f"{where}: give either values or min/max, not both")
            return _parse_levels(name, spec["values"], design_kind)
        if f.kind in ("bool", "choice"):
            raise ValueError(f"{where}: a {f.kind} factor takes a list of levels, not a range")
        if "min" not in spec or "max" not in spec:
            raise ValueError(f"{where}: a range needs both min and max")
        lo, hi = _check_value(name, f, spec["min"]), _check_value(name, f, spec["max"])
        if lo > hi:
            raise ValueError(f"{where}: empty range, min {lo!r} > max {hi!r}")
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise ValueError(f"{where}: log must be true or false, got {log!r}")
        if log and lo <= 0:
            raise ValueError(f"{where}: a log range needs min > 0, got {lo!r}")
        num = spec.get("num")
        if num is not None and (isinstance(num, bool) or not isinstance(num, int) or num < 1):
            raise ValueError(f"{where}: num must be an integer >= 1, got {num!r}")
        if design_kind == "grid":
            if f.kind == "int" and num is None:
                return Levels(values=tuple(range(int(lo), int(hi) + 1)))
            if num is None:
                raise ValueError(f"{where}: a grid range needs num (the number of levels)")
            lv = Levels(lo=lo, hi=hi, num=num, log=log)
            vals = tuple(_check_value(name, f, v) for v in lv.grid())
            return Levels(values=tuple(dict.fromkeys(vals)))
        return Levels(lo=lo, hi=hi, num=num, log=log)
    vals = spec if isinstance(spec, (list, tuple)) else [spec]
    if len(vals) == 0:
        raise ValueError(f"{where}: empty list of levels")
    vals = tuple(_check_value(name, f, v) for v in vals)
    if len(set(vals)) != len(vals):
        raise ValueError(f"{where}: repeated level in {list(vals)}")
    return Levels(values=vals)


def _check_int(what, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ValueError(f"sweep design: {what} must be an integer >= {lo}, got {v!r}")
    return v


@dataclasses.dataclass(frozen=True)
class SweepDesign:
    """A validated sweep design (see the module docstring and docs/sweeps.md)."""

    name: str
    scenario: str = "exp3"  # experiment name or scenario file path
    seed: int = 0
    replicates: int = 1
    design: str = "grid"  # "grid" | "random"
    samples: int | None = None  # design points of a random design
    chunk: int | None = None  # runs per chunk (default ~2048)
    block: int = DEFAULT_BLOCK  # runs per vmapped block
    factors: tuple[tuple[str, Levels], ...] = ()
    base_dir: str = "."  # where a relative scenario path is resolved

    _KEYS = ("name", "scenario", "seed", "replicates", "design", "samples", "chunk", "block")

    @classmethod
    def from_dict(cls, d: dict, base_dir: str | Path = ".") -> SweepDesign:
        if not isinstance(d, dict):
            raise ValueError(f"sweep design must be a mapping, got {type(d).__name__}")
        bad = set(d) - set(cls._KEYS) - {"factors"}
        if bad:
            raise ValueError(
                f"sweep design: unknown key(s) {sorted(bad)}; known: "
                f"{', '.join(cls._KEYS + ('factors',))}"
            )
        name = d.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"sweep design: name must be a non-empty string, got {name!r}")
        kind = d.get("design", "grid")
        if kind not in ("grid", "random"):
            raise ValueError(f"sweep design: design must be 'grid' or 'random', got {kind!r}")
        samples = d.get("samples")
        if kind == "random":
            if samples is None:
                raise ValueError("sweep design: a random design needs samples (design points)")
            _check_int("samples", samples)
        elif samples is not None:
            raise ValueError("sweep design: samples is only for design = 'random'")
        scenario = d.get("scenario", "exp3")
        if not isinstance(scenario, str):
            raise ValueError(f"sweep design: scenario must be a string, got {scenario!r}")
        factors = d.get("factors", {})
        if not isinstance(factors, dict):
            raise ValueError("sweep design: factors must be a mapping of factor -> levels")
        parsed = tuple((k, _parse_levels(k, v, kind)) for k, v in factors.items())
        chunk = d.get("chunk")
        if chunk is not None:
            _check_int("chunk", chunk)
        out = cls(
            name=name,
            scenario=scenario,
            seed=_check_int("seed", d.get("seed", 0), lo=0),
            replicates=_check_int("replicates", d.get("replicates", 1)),
            design=kind,
            samples=samples,
            chunk=chunk,
            block=_check_int("block", d.get("block", DEFAULT_BLOCK)),
            factors=parsed,
            base_dir=str(base_dir),
        )
        out.base_scenario()  # fail early on a bad scenario
        if out.n_runs > 2**31 - 1:
            raise ValueError(f"sweep design: {out.n_runs} runs is more than 2^31 - 1")
        return out

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self._KEYS}
        d["factors"] = {k: lv.to_json() for k, lv in self.factors}
        return {k: v for k, v in d.items() if v is not None}

    @property
    def factor_names(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.factors)

    @property
    def n_points(self) -> int:
        if self.design == "random":
            return int(self.samples)
        return int(np.prod([len(lv.values) for _, lv in self.factors])) if self.factors else 1

    @property
    def n_runs(self) -> int:
        return self.n_points * self.replicates

    def base_scenario(self, experiment: str | None = None) -> Scenario:
        """The base scenario (an experiment on the SIM plant, or a scenario file)."""
        name = experiment or self.scenario
        if name in EXPERIMENTS:
            return EXPERIMENTS[name].replace(plant="sim")
        if experiment is not None:
            raise ValueError(f"sweep factor 'experiment': unknown experiment {name!r}")
        path = Path(name)
        if not path.is_absolute():
            path = Path(self.base_dir) / path
        if not path.is_file():
            raise ValueError(
                f"sweep design: scenario {name!r} is neither an experiment "
                f"({', '.join(sorted(EXPERIMENTS))}) nor a scenario file ({path} not found)"
            )
        return load_scenario(path)

    def fingerprint(self) -> str:
        d = self.to_dict()
        d.pop("chunk", None)  # chunking does not change results
        if self.scenario not in EXPERIMENTS:
            d["scenario_content"] = self.base_scenario().to_dict()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_design(path: str | Path) -> SweepDesign:
    """A sweep design from a .toml, .yaml/.yml or .json file."""
    path = Path(path)
    return SweepDesign.from_dict(read_mapping_file(path, "sweep design"), base_dir=path.parent)


# --- expansion ----------------------------------------------------------------------------------
def expand(design: SweepDesign) -> dict[str, list]:
    """Design points -> {factor: [value per point]} (grid: row-major in the design's order)."""
    names = design.factor_names
    if design.design == "grid":
        pts = list(itertools.product(*[lv.values for _, lv in design.factors]))
        return {k: [p[i] for p in pts] for i, k in enumerate(names)}
    rng = np.random.default_rng(design.seed)
    return {k: lv.sample(rng, design.n_points, FACTORS[k].kind) for k, lv in design.factors}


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


# --- the batched program --------------------------------------------------------------------------
def _bind_rta(rta, names, values):
    """A copy of the filter whose RTAParams fields `names` hold the traced `values`.

    Values were validated on the host (``plan``); the copy bypasses __post_init__ because the
    fields are tracers here. Only fields used arithmetically by the filter are bound.
    """
    if rta is None or not names:
        return rta
    p = copy.copy(rta.params)
    for i, k in enumerate(names):
        object.__setattr__(p, FACTORS[k].attr, values[i])
    f = copy.copy(rta)
    object.__setattr__(f, "params", p)
    return f


@functools.partial(
    jax.jit,
    static_argnames=("plant", "policy", "rta", "config", "num_steps", "n_wp", "rta_names", "mesh"),
)
def _chunk_program(
    plant, policy, rta, config, num_steps, n_wp, rta_names, mesh, keys, start, wps, acc, rv, tmo
):
    """Blocks of runs: keys (NB, B, 2), start (NB, B, A, 3), wps (NB, B, A, W, 3), acc (NB, B),
    rv (NB, B, len(rta_names)), tmo () -> summaries (NB, B, ...). Blocks run one after another
    on each device (lax.map), runs within a block in a vmap."""

    def one(key, start, wps, acc, rv, tmo):
        r = _bind_rta(rta, rta_names, rv)
        run = scenario_program(
            plant, policy, r, config, num_steps, False, n_wp, start, wps, tmo, acc
        )
        s = run(key)[0]
        return {k: s[k] for k in METRICS}

    def blocks(keys, start, wps, acc, rv, tmo):
        block = jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None))
        return jax.lax.map(lambda b: block(*b, tmo), (keys, start, wps, acc, rv))

    if mesh is not None:
        from jaxsat.sharding import shard_map_batch

        blocks = shard_map_batch(blocks, mesh, n_batched=5, n_replicated=1)
    return blocks(keys, start, wps, acc, rv, tmo)


@jax.jit
def _run_keys(seed, run_ids):
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(run_ids)


def run_keys(seed: int, run_ids) -> np.ndarray:
    """Per-run PRNG keys fold_in(PRNGKey(seed), run_id) -> (R, 2) uint32."""
    return np.asarray(_run_keys(jnp.uint32(seed), jnp.asarray(run_ids, jnp.uint32)))


def _layout(n: int, block: int, chunk: int, ndev: int) -> tuple[int, int, int]:
    """(block size, blocks per chunk, number of chunks) for a group of n runs.

    The block size depends only on the design and the group (never on the devices), so each
    run is computed by the same per-block program everywhere. Blocks per chunk: a multiple of
    the device count, at most ~chunk runs, choosing the fewest padded blocks (then the largest).
    """
    b = min(block, -(-n // 8) * 8)  # never larger than the group (rounded up to 8)
    nblocks = -(-n // b)
    kmax = max(1, -(-chunk // (b * ndev)))
    best = None
    for k in range(1, kmax + 1):
        per_chunk = k * ndev
        n_chunks = -(-nblocks // per_chunk)
        cost = (n_chunks * per_chunk, -per_chunk)
        if best is None or cost < best[0]:
            best = (cost, per_chunk, n_chunks)
    return b, best[1], best[2]


# --- storage ------------------------------------------------------------------------------------
class _Store:
    """Results table on disk: manifest check, ids already written, append, read."""

    def __init__(self, path: Path, manifest: dict):
        self.path = path
        self.manifest = manifest

    @property
    def manifest_path(self) -> Path:
        raise NotImplementedError

    def open(self):
        mp = self.manifest_path
        if mp.is_file():
            old = json.loads(mp.read_text())
            for k in ("format", "fingerprint", "policy", "columns"):
                if old.get(k) != self.manifest.get(k):
                    raise ValueError(
                        f"sweep output {self.path} holds results of a different sweep "
                        f"({k} differs: {old.get(k)!r} vs {self.manifest.get(k)!r}); "
                        "choose another --out or delete it"
                    )
            self.manifest["chunk"] = old.get("chunk", self.manifest["chunk"])
        elif self.path.exists() and not self._empty():
            raise ValueError(
                f"sweep output {self.path} exists and is not a jaxsat sweep table (no "
                f"{mp.name}); choose another --out"
            )
        else:
            self._create()
            tmp = mp.with_name("." + mp.name + ".tmp")
            tmp.write_text(json.dumps(self.manifest, indent=2))
            os.replace(tmp, mp)
        return self

    def _empty(self) -> bool:
        return self.path.is_dir() and not any(self.path.iterdir())


class ParquetStore(_Store):
    """A directory of part-NNNNNN.parquet files, one per chunk, each written atomically."""

    @property
    def manifest_path(self) -> Path:
        return self.path / "_sweep.json"

    def _create(self):
        self.path.mkdir(parents=True, exist_ok=True)

    def done_ids(self) -> set[int]:
        import pyarrow.parquet as pq

        ids: set[int] = set()
        for f in sorted(self.path.glob("part-*.parquet")):
            ids.update(pq.read_table(f, columns=["run_id"]).column(0).to_pylist())
        return ids

    def write(self, table, seq: int):
        import pyarrow.parquet as pq

        dest = self.path / f"part-{seq:06d}.parquet"
        if dest.exists():  # a partly done chunk cannot happen here (atomic writes)
            dest = self.path / f"part-{seq:06d}-{time.time_ns()}.parquet"
        tmp = self.path / f".{dest.name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, dest)

    def read(self):
        return read_results(self.path)


class CSVStore(_Store):
    """One CSV file; each chunk's rows appended with one write, flushed and fsynced."""

    @property
    def manifest_path(self) -> Path:
        return self.path.with_name(self.path.name + ".sweep.json")

    def _empty(self) -> bool:
        return self.path.is_file() and self.path.stat().st_size == 0

    def _create(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "w") as f:
            f.write(",".join(self.manifest["columns"]) + "\n")

    def done_ids(self) -> set[int]:
        import csv

        with open(self.path, "rb+") as f:  # drop a torn last line (killed mid-write)
            data = f.read()
            if data and not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)
        with open(self.path, newline="") as f:
            r = csv.reader(f)
            next(r, None)
            return {int(row[0]) for row in r if row}

    def write(self, table, seq: int):
        import io

        import pyarrow.csv as pcsv

        buf = io.BytesIO()
        pcsv.write_csv(table, buf, pcsv.WriteOptions(include_header=False))
        with open(self.path, "ab") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())

    def read(self):
        return read_results(self.path)


def read_results(path: str | Path):
    """A sweep table (Parquet directory or CSV file) as a pyarrow.Table sorted by run_id."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    path = Path(path)
    t = pcsv.read_csv(path) if path.suffix == ".csv" else pq.read_table(path)
    return t.sort_by("run_id")


def _columns(design: SweepDesign) -> list[str]:
    return ["run_id", "point", "replicate", *design.factor_names, *METRICS]


def _policy_fingerprint(policy_path) -> str:
    from jaxsat.training.checkpoints import SHIPPED_POLICY_DIR

    p = Path(policy_path) if policy_path is not None else Path(SHIPPED_POLICY_DIR)
    h = hashlib.sha256()
    files = sorted(p.rglob("*")) if p.is_dir() else [p]
    for f in files:
        if f.is_file() and f.stat().st_size < 256 * 2**20:
            h.update(f.relative_to(p).as_posix().encode() if p.is_dir() else b"")
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


# --- progress -------------------------------------------------------------------------------------
def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """A one-line progress bar with rate and ETA on stderr (a line per update if not a tty)."""

    def __init__(self, total: int, done: int, name: str, stream=None, enabled: bool = True):
        self.total, self.done, self.name = total, done, name
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.new = 0
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, n: int, note: str = ""):
        self.done += n
        self.new += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        rate = self.new / el if el > 0 else 0.0
        left = self.total - self.done
        eta = _fmt_s(left / rate) if rate > 0 else "?"
        frac = self.done / max(self.total, 1)
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        line = (
            f"{self.name} [{bar}] {self.done:,}/{self.total:,} runs ({100 * frac:.0f}%) "
            f"{60 * rate:,.0f} runs/min, elapsed {_fmt_s(el)}, ETA {eta} {note}"
        )
        if self.tty:
            self.stream.write("\r" + line.ljust(120))
            if self.done >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# --- running --------------------------------------------------------------------------------------
def _rows(design, pts, run_ids, metrics) -> dict[str, np.ndarray]:
    R = design.replicates
    point = run_ids // R
    cols = {"run_id": run_ids, "point": point, "replicate": run_ids % R}
    for k in design.factor_names:
        cols[k] = np.asarray([pts[k][p] for p in point])
    for k in METRICS:
        cols[k] = np.asarray(metrics[k], np.float64 if k != "targets_reached" else np.int64)
    return cols


def run_sweep(
    design: SweepDesign,
    policy: Callable,
    out: str | Path | None = None,
    *,
    chunk: int | None = None,
    mesh=None,
    progress: bool = True,
    policy_id: str = "",
    max_chunks: int | None = None,
    config: RunConfig = RunConfig(),
    log: Callable[[str], None] | None = None,
):
    """Run (or resume) a sweep; returns the results table (pyarrow.Table sorted by run_id).

    out: ``*.parquet`` (directory of parts) or ``*.csv``; None keeps results in memory.
    chunk: target runs per chunk (default: the design's, else ~2048); mesh: devices to split
    the blocks over (default: all of ``jax.devices()``; pass a one-device mesh to pin one).
    policy_id: recorded in the manifest; resuming with another policy is refused.
    max_chunks: stop after computing this many chunks (re-run to continue).
    """
    import pyarrow as pa

    from jaxsat.sharding import batch_mesh, shard_batch, to_host

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    mesh = batch_mesh() if mesh is None else mesh
    ndev = mesh.size
    groups = plan(design)
    pts = expand(design)
    columns = _columns(design)
    manifest = {
        "format": MANIFEST_FORMAT,
        "fingerprint": design.fingerprint(),
        "policy": policy_id,
        "columns": columns,
        "chunk": int(chunk or design.chunk or DEFAULT_CHUNK),
        "design": design.to_dict(),
    }
    store = None
    done: set[int] = set()
    if out is not None:
        out = Path(out)
        if out.suffix == ".csv":
            store = CSVStore(out, manifest)
        elif out.suffix == ".parquet":
            store = ParquetStore(out, manifest)
        else:
            raise ValueError(f"sweep output {out}: expected a .parquet or .csv path")
        store.open()
        done = store.done_ids()
        valid = set(range(design.n_runs))
        stray = done - valid
        if stray:
            raise ValueError(f"sweep output {out}: holds run ids outside the design ({len(stray)})")
        if done:
            log(f"resuming {out}: {len(done):,} of {design.n_runs:,} runs already written")
    chunk_runs = manifest["chunk"]
    bar = Progress(design.n_runs, len(done), design.name, enabled=progress)
    mem_parts: list = []
    seq = computed = 0
    for gi, g in enumerate(groups):
        n = len(g.run_ids)
        b, per_chunk, n_chunks = _layout(n, design.block, chunk_runs, ndev)
        span = b * per_chunk
        n_wp = tuple(int(v) for v in g.scenario.arrays()["n_waypoints"])
        for ci in range(n_chunks):
            sl = slice(ci * span, min((ci + 1) * span, n))
            ids = g.run_ids[sl]
            missing = np.array([i not in done for i in ids])
            if not missing.any():
                seq += 1
                continue
            if max_chunks is not None and computed >= max_chunks:
                log(f"stopped after {computed} chunk(s) (max_chunks); re-run to continue")
                return store.read() if store is not None else _mem_table(mem_parts)
            m = len(ids)
            idx = np.minimum(np.arange(span), m - 1)  # pad by repeating the last run
            arrays = (
                run_keys(design.seed, ids[idx]),
                g.start[sl][idx],
                g.wps[sl][idx],
                g.acc[sl][idx],
                g.rta_vals[sl][idx],
            )
            arrays = tuple(a.reshape((per_chunk, b) + a.shape[1:]) for a in arrays)
            res = _chunk_program(
                g.plant,
                policy,
                g.rta,
                config,
                g.n_steps,
                n_wp,
                g.rta_names,
                mesh if ndev > 1 else None,
                *(shard_batch(a, mesh) if ndev > 1 else jnp.asarray(a) for a in arrays),
                jnp.float64(g.scenario.waypoint_timeout),
            )
            res = {k: v.reshape(-1)[:m][missing] for k, v in to_host(res).items()}
            cols = _rows(design, pts, ids[missing], res)
            table = pa.table({c: cols[c] for c in columns})
            if store is not None:
                store.write(table, seq)
            else:
                mem_parts.append(table)
            done.update(int(i) for i in ids[missing])
            seq += 1
            computed += 1
            bar.update(int(missing.sum()), f"(program {gi + 1}/{len(groups)})")
    return store.read() if store is not None else _mem_table(mem_parts)


def _mem_table(parts):
    import pyarrow as pa

    return pa.concat_tables(parts).sort_by("run_id") if parts else None


# --- figure ---------------------------------------------------------------------------------------
def summary_figure(table, design: SweepDesign, path: str | Path) -> Path | None:
    """PNG grid: each metric (rows) against each factor with more than one level (columns).

    Few levels: mean +- SD per level over the runs; many (random designs): the runs as points
    and the mean of ten quantile bins. Without a varying factor: a histogram per metric.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    factors = [k for k in design.factor_names if len(np.unique(cols[k].astype(str))) > 1]
    metrics = [m for m in METRICS if np.isfinite(cols[m].astype(float)).any()]
    if not metrics:
        return None
    nc = max(1, len(factors))
    fig, axes = plt.subplots(
        len(metrics), nc, figsize=(3.2 * nc + 0.8, 2.2 * len(metrics)), squeeze=False
    )
    for i, m in enumerate(metrics):
        y = cols[m].astype(float)
        for j in range(nc):
            ax = axes[i, j]
            if not factors:
                ax.hist(y[np.isfinite(y)], bins=30, color="tab:blue")
                ax.set_xlabel(m, fontsize=7)
                continue
            f = factors[j]
            x = cols[f]
            numeric = FACTORS[f].kind in ("float", "int")
            levels = np.unique(x)
            if len(levels) <= 12 or not numeric:
                pos = levels.astype(float) if numeric else np.arange(len(levels))
                mu = [
                    np.nanmean(np.where(np.isfinite(y[x == lv]), y[x == lv], np.nan))
                    for lv in levels
                ]
                sd = [
                    np.nanstd(np.where(np.isfinite(y[x == lv]), y[x == lv], np.nan))
                    for lv in levels
                ]
                ax.errorbar(pos, mu, yerr=sd, fmt="o-", ms=3, capsize=2, lw=1)
                if not numeric:
                    ax.set_xticks(pos, [str(v) for v in levels], fontsize=7)
            else:
                xf = x.astype(float)
                ok = np.isfinite(y)
                ax.plot(xf[ok], y[ok], ".", ms=1.5, alpha=0.3, color="tab:gray")
                q = np.quantile(xf, np.linspace(0, 1, 11))
                bins = np.clip(np.searchsorted(q, xf, side="right") - 1, 0, 9)
                cx = [xf[bins == k].mean() for k in range(10) if (ok & (bins == k)).any()]
                cy = [y[ok & (bins == k)].mean() for k in range(10) if (ok & (bins == k)).any()]
                ax.plot(cx, cy, "o-", ms=3, color="tab:blue")
            if i == len(metrics) - 1:
                ax.set_xlabel(f, fontsize=8)
            if j == 0:
                ax.set_ylabel(m, fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle(f"sweep {design.name}: {len(y):,} runs", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / fig.get_figheight()))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- CLI ------------------------------------------------------------------------------------------
def _default_out(design: SweepDesign) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in design.name)
    return Path("results") / f"sweep_{safe}.parquet"


def main(args) -> int:
    """``evaluate.py sweep``: args.config, args.out, args.policy, args.chunk."""
    import jaxsat

    design = load_design(args.config)
    out = Path(args.out) if args.out else _default_out(design)
    groups = plan(design)
    print(
        f"sweep {design.name}: {design.n_points:,} design points x {design.replicates} "
        f"replicate(s) = {design.n_runs:,} runs in {len(groups)} program(s) on "
        f"{jax.device_count()} device(s) -> {out}",
        file=sys.stderr,
    )
    policy = jaxsat.load_policy(args.policy)
    t0 = time.perf_counter()
    table = run_sweep(
        design,
        policy,
        out,
        chunk=args.chunk,
        policy_id=_policy_fingerprint(args.policy),
        max_chunks=getattr(args, "max_chunks", None),
    )
    el = time.perf_counter() - t0
    if table is None or table.num_rows < design.n_runs:
        n = 0 if table is None else table.num_rows
        print(f"{n:,}/{design.n_runs:,} runs written to {out}", file=sys.stderr)
        return 0
    print(f"{table.num_rows:,} runs in {out} ({el:.1f} s this session)")
    for m in METRICS:
        v = table.column(m).to_numpy().astype(float)
        v = v[np.isfinite(v)]
        if v.size:
            print(f"{m:>24}: mean {v.mean():12.4f}  sd {v.std():10.4f}  min {v.min():12.4f}")
    fig = summary_figure(table, design, out.with_name(out.stem + "_summary.png"))
    if fig is not None:
        print(f"wrote {fig}")
    return 0
