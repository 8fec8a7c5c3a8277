"""Sweep designs: factors, their levels, the validated design and its expansion to points."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path

import numpy as np

from jaxsat.scenarios import EXPERIMENTS, Scenario, load_scenario
from jaxsat.validation import describe, load_input

DEFAULT_BLOCK = 512  # runs per vmapped block (per device): bounds working memory
DEFAULT_CHUNK = 2048  # target runs per chunk (unit of progress and of writing)
#: Most design points a sweep may have: each is validated and planned on the host at about
#: 1 ms a point (100,000 points: ~80 s measured), so 10^6 points are ~15 minutes of planning
MAX_DESIGN_POINTS = 1_000_000


from jaxsat.sweep.factors import FACTORS, Factor  # noqa: E402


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
        raise ValueError(f"{where}: level {describe(v)} is not a number")
    if isinstance(v, int) and abs(v) > 2**63 - 1 or not math.isfinite(v):
        raise ValueError(f"{where}: level {describe(v)} is not a finite number")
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


def _parse_levels(name: str, spec, design_kind: str, factors=None) -> Levels:
    """A factor's levels from the design file (factors: the factor table, default FACTORS)."""
    factors = FACTORS if factors is None else factors
    if name not in factors:
        raise ValueError(f"unknown sweep factor {name!r}; known factors: {', '.join(factors)}")
    f = factors[name]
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
            return _parse_levels(name, spec["values"], design_kind, factors)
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
            count = num if num is not None else (int(hi) - int(lo) + 1 if f.kind == "int" else 0)
            if count > MAX_DESIGN_POINTS:
                raise ValueError(
                    f"{where}: a grid of {count:,} levels is more than the {MAX_DESIGN_POINTS:,} "
                    "design points a sweep may have: lower num or split the sweep"
                )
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


def _check_int(what, v, lo=1, hi=2**31 - 1):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or v > hi:
        raise ValueError(
            f"sweep design: {what} must be an integer in [{lo}, {hi:,}], got {describe(v)}"
        )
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
        bad = set(d) - set(cls._KEYS) - {"factors", "task"}
        if bad:
            raise ValueError(
                f"sweep design: unknown key(s) {sorted(bad)}; known: "
                f"{', '.join(cls._KEYS + ('factors', 'task'))}"
            )
        if d.get("task", "waypoint") != "waypoint":  # the scenario sweep is the waypoint task's
            raise ValueError(
                f"sweep design: task {d['task']!r} is a task sweep (jaxsat.sweep.tasks.TaskSweep,"
                " docs/sweeps.md); this design class runs task = 'waypoint'"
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
            _check_int("samples", samples, hi=MAX_DESIGN_POINTS)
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
            seed=_check_int("seed", d.get("seed", 0), lo=0, hi=2**32 - 1),
            replicates=_check_int("replicates", d.get("replicates", 1)),
            design=kind,
            samples=samples,
            chunk=chunk,
            block=_check_int("block", d.get("block", DEFAULT_BLOCK)),
            factors=parsed,
            base_dir=str(base_dir),
        )
        if out.n_points > MAX_DESIGN_POINTS:
            raise ValueError(
                f"sweep design: {out.n_points:,} design points is more than the "
                f"{MAX_DESIGN_POINTS:,} a sweep may have: fewer levels, or split the sweep"
            )
        if out.n_runs > 2**31 - 1:
            raise ValueError(
                f"sweep design: {out.n_runs:,} runs ({out.n_points:,} points x "
                f"{out.replicates:,} replicates) is more than the 2^31 - 1 run ids a table holds"
            )
        out.base_scenario()  # fail early on a bad scenario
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

    def fingerprint(self, points: dict | None = None) -> str:
        """Hash of what determines the results (explicit points included when given)."""
        d = self.to_dict()
        d.pop("chunk", None)  # chunking does not change results
        if self.scenario not in EXPERIMENTS:
            d["scenario_content"] = self.base_scenario().to_dict()
        if points is not None:
            h = hashlib.sha256()
            for k in self.factor_names:
                v = np.asarray(points[k])
                h.update(k.encode() + (v.tobytes() if v.dtype != object else repr(v).encode()))
            d["points"] = h.hexdigest()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_design(path: str | Path) -> SweepDesign:
    """A sweep design from a .toml, .yaml/.yml or .json file (errors name the file)."""
    path = Path(path)
    return load_input(path, "sweep design", lambda d: SweepDesign.from_dict(d, path.parent))


# --- expansion ----------------------------------------------------------------------------------
def expand(design: SweepDesign) -> dict[str, list]:
    """Design points -> {factor: [value per point]} (grid: row-major in the design's order)."""
    names = design.factor_names
    if design.design == "grid":
        pts = list(itertools.product(*[lv.values for _, lv in design.factors]))
        return {k: [p[i] for p in pts] for i, k in enumerate(names)}
    rng = np.random.default_rng(design.seed)
    return {k: lv.sample(rng, design.n_points, FACTORS[k].kind) for k, lv in design.factors}
