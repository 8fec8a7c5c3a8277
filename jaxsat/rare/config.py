"""Rare-event configs: scenario, plant, RTA preset, event, method, budget and perturbations.

Validated like sweep designs (``jaxsat.sweep.design``) and with the same factor names
(``jaxsat.sweep.factors.FACTORS``). Format in docs/rare.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from jaxsat.constants import RTA_SETTINGS
from jaxsat.envs.episodes import episode_filter, episode_metric_names
from jaxsat.envs.registry import task_params
from jaxsat.metrics import NOT_APPLICABLE
from jaxsat.rare.search import SMOOTH_METRICS
from jaxsat.rare.spec import Event, Perturb, _err, _parse_perturb, parse_event
from jaxsat.rta.zoo.registry import closed_loop_names, rta_setting
from jaxsat.sweep.design import MAX_DESIGN_POINTS, SweepDesign, _check_value
from jaxsat.sweep.factors import FACTORS, Factor
from jaxsat.validation import describe, load_input

__all__ = ["RTA_PRESETS", "RareConfig", "load_rare_config"]

#: "off", a filter preset or an RTA zoo filter the closed loop takes, applied as the sweep
#: factor ``rta_preset`` (so the robust one is fitted to each run's plant: its period, latency,
#: jitter and model-error bound; a zoo filter is built on the run's plant)
RTA_PRESETS = RTA_SETTINGS + closed_loop_names()
METHODS = ("mc", "ce", "search")
#: Registered tasks a config may name (``task = "docking"``): their episodes with perturbed
#: start factors (``jaxsat.envs.episodes.START_FACTORS``)
RARE_TASKS = ("docking",)
#: Metrics of the RTA filter's activity: constant 0 with the RTA off.
_RTA_METRICS = ("rta_active_fraction", "mean_intervention")


_SECTIONS = {
    "ce": {
        "rho": 0.1,
        "runs_per_level": 1000,
        "final_runs": None,
        "max_levels": 20,
        "min_sd": 0.5,
    },
    "search": {"restarts": 8, "lr": 0.05, "box_sd": 3.0, "temperature": None},
}


@dataclasses.dataclass(frozen=True)
class RareConfig:
    """A validated rare-event config (see docs/rare.md)."""

    name: str
    scenario: str
    plant: str
    rta: str
    event: Event
    method: str
    budget: int
    seed: int
    perturb: tuple[Perturb, ...]
    fixed: tuple[tuple[str, object], ...] = ()
    block: int = 512
    chunk: int | None = None
    ce: tuple[tuple[str, object], ...] = ()
    search: tuple[tuple[str, object], ...] = ()
    base_dir: str = "."
    raw: str = "{}"  # the config as given (JSON), for the fingerprint
    task: str = "waypoint"  # "waypoint" (scenario runs) or a registered task (episodes)
    params: tuple[tuple[str, object], ...] = ()  # the task's parameters (task != waypoint)

    _KEYS = (
        "name",
        "scenario",
        "plant",
        "rta",
        "event",
        "method",
        "budget",
        "seed",
        "block",
        "chunk",
        "perturb",
        "fixed",
        "ce",
        "search",
        "task",
        "params",
    )

    @classmethod
    def from_dict(cls, d: dict, base_dir: str | Path = ".") -> RareConfig:
        if not isinstance(d, dict):
            raise _err(f"must be a mapping, got {type(d).__name__}")
        bad = set(d) - set(cls._KEYS)
        if bad:
            raise _err(f"unknown key(s) {sorted(bad)}; known: {', '.join(cls._KEYS)}")
        for k in ("event", "method", "budget", "perturb"):
            if k not in d:
                raise _err(f"{k!r} is required")
        if d.get("task", "waypoint") != "waypoint":
            return cls._from_task_dict(d, base_dir)
        if "params" in d:
            raise _err("params are a task's parameters: set task (e.g. 'docking') too")
        name = d.get("name", "rare")
        if not isinstance(name, str) or not name.strip():
            raise _err(f"name must be a non-empty string, got {name!r}")
        scenario = d.get("scenario", "exp3")
        if not isinstance(scenario, str):
            raise _err(f"scenario must be a string, got {scenario!r}")
        plant = d.get("plant", "sim")
        _check_value("plant", FACTORS["plant"], plant)
        rta = d.get("rta", "off")
        if isinstance(rta, bool):
            rta = "default" if rta else "off"
        if rta not in RTA_PRESETS:
            raise _err(
                f"rta must be one of {', '.join(RTA_SETTINGS)} (or false) or an RTA zoo "
                f"filter ({', '.join(closed_loop_names())}), got {rta!r}"
            )
        method = d["method"]
        if method not in METHODS:
            raise _err(f"method must be one of {', '.join(METHODS)}, got {method!r}")

        def posint(k, v, lo=1, hi=2**31 - 1):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise _err(f"{k} must be an integer in [{lo}, {hi:,}], got {describe(v)}")
            return v

        budget = posint("budget", d["budget"])
        seed = posint("seed", d.get("seed", 0), lo=0, hi=2**32 - 1)
        block = posint("block", d.get("block", 512))
        chunk = d.get("chunk")
        if chunk is not None:
            posint("chunk", chunk)
        per = d["perturb"]
        if not isinstance(per, dict) or not per:
            raise _err("perturb must hold at least one [perturb.<factor>] table")
        perturb = tuple(_parse_perturb(k, v) for k, v in per.items())
        fixed = d.get("fixed", {})
        if not isinstance(fixed, dict):
            raise _err("fixed must be a mapping factor -> value")
        fx = []
        for k, v in fixed.items():
            if k not in FACTORS:
                raise _err(f"unknown factor {k!r} in [fixed]; known factors: {', '.join(FACTORS)}")
            if k in per:
                raise _err(f"factor {k!r} is both perturbed and fixed")
            if k in ("plant", "rta", "experiment"):
                raise _err(f"[fixed]: set {k!r} with the top-level key, not as a factor")
            fx.append((k, _check_value(k, FACTORS[k], v)))
        sections = {}
        for sec, defaults in _SECTIONS.items():
            s = d.get(sec, {})
            if not isinstance(s, dict):
                raise _err(f"[{sec}] must be a table")
            bad = set(s) - set(defaults)
            if bad:
                raise _err(f"[{sec}]: unknown key(s) {sorted(bad)}; known: {', '.join(defaults)}")
            sections[sec] = tuple({**defaults, **s}.items())
        out = cls(
            name=name,
            scenario=scenario,
            plant=plant,
            rta=rta,
            event=parse_event(d["event"]),
            method=method,
            budget=budget,
            seed=seed,
            perturb=perturb,
            fixed=tuple(fx),
            block=block,
            chunk=chunk,
            ce=sections["ce"],
            search=sections["search"],
            base_dir=str(base_dir),
            raw=json.dumps(d, sort_keys=True, default=str),
        )
        out._check_sections()
        scen = out.sweep_design(1).base_scenario()  # fail early on a bad scenario
        out._check_event_applies(scen)
        return out

    @classmethod
    def _from_task_dict(cls, d: dict, base_dir) -> RareConfig:
        """A config on a registered task's episodes (``jaxsat.envs.episodes``): perturbed
        start factors, the task's metrics, methods mc and ce."""
        task = d["task"]
        if task not in RARE_TASKS:
            raise _err(f"task must be waypoint or one of {', '.join(RARE_TASKS)}, got {task!r}")
        for k in ("scenario", "plant", "fixed", "search"):
            if k in d:
                raise _err(f"{k!r} does not apply to task {task!r}: set its parameters in [params]")
        name = d.get("name", "rare")
        if not isinstance(name, str) or not name.strip():
            raise _err(f"name must be a non-empty string, got {name!r}")
        params = d.get("params", {})
        if not isinstance(params, dict):
            raise _err("params must be a mapping of task parameter -> value")
        try:
            task_params(task, **params)
        except (ValueError, TypeError) as e:
            raise _err(f"[params]: {e}") from None
        items = tuple(sorted(params.items()))
        rta = d.get("rta", "off")
        if isinstance(rta, bool):
            rta = "default" if rta else "off"
        try:
            episode_filter(rta_setting(rta, "rta"), task, items)
        except ValueError as e:
            raise _err(str(e)) from None
        method = d["method"]
        if method not in ("mc", "ce"):
            raise _err(
                f"method must be mc or ce on task {task!r} (search needs the waypoint "
                f"runs' smooth surrogates), got {method!r}"
            )
        metrics = (*episode_metric_names(task), "rta_active_fraction", "mean_intervention")
        table = {
            "start_distance": Factor(
                "start_distance", "float", "task", "data", "start distance, m"
            ),
            "start_speed": Factor("start_speed", "float", "task", "data", "start speed, m/s"),
        }
        per = d["perturb"]
        if not isinstance(per, dict) or not per:
            raise _err("perturb must hold at least one [perturb.<factor>] table")
        perturb = tuple(_parse_perturb(k, v, table) for k, v in per.items())
        for k in ("budget", "seed", "block"):
            v = d.get(k, {"seed": 0, "block": 512}.get(k))
            lo = 0 if k == "seed" else 1
            hi = 2**32 - 1 if k == "seed" else MAX_DESIGN_POINTS
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise _err(f"{k} must be an integer in [{lo}, {hi:,}], got {describe(v)}")
        out = cls(
            name=name,
            scenario="",
            plant="",
            rta=rta,
            event=parse_event(d["event"], metrics),
            method=method,
            budget=d["budget"],
            seed=d.get("seed", 0),
            perturb=perturb,
            block=d.get("block", 512),
            ce=tuple({**_SECTIONS["ce"], **d.get("ce", {})}.items()),
            search=tuple(_SECTIONS["search"].items()),
            base_dir=str(base_dir),
            raw=json.dumps(d, sort_keys=True, default=str),
            task=task,
            params=items,
        )
        bad = set(d.get("ce", {})) - set(_SECTIONS["ce"])
        if bad:
            raise _err(f"[ce]: unknown key(s) {sorted(bad)}; known: {', '.join(_SECTIONS['ce'])}")
        out._check_sections()
        for c in out.event.clauses:
            if c.metric in _RTA_METRICS and rta == "off":
                raise _err(f"event {str(c)!r}: {c.metric} is 0 in every run with rta = 'off'")
        return out

    def _check_event_applies(self, scen) -> None:
        """Refuse an event on a metric that has no value in these runs (it would give p = 0
        or 1 by construction): the agent-agent separation of a lone agent (+inf), the RTA's
        activity with the RTA off (0)."""

        for c in self.event.clauses:
            need = NOT_APPLICABLE.get(c.metric)
            if need is not None and scen.n_agents < need:
                raise _err(
                    f"event {str(c)!r}: {c.metric} needs at least {need} agents and scenario "
                    f"{self.scenario!r} has {scen.n_agents} (it is not applicable: +inf in "
                    "every run); choose a multi-agent scenario or another metric"
                )
            if c.metric in _RTA_METRICS and self.rta == "off":
                raise _err(
                    f"event {str(c)!r}: {c.metric} is 0 in every run with rta = 'off' (not "
                    "applicable); set rta to a filter preset or choose another metric"
                )

    def _check_sections(self):
        ce, se = dict(self.ce), dict(self.search)

        def num(sec, k, v, lo, hi, integer=False):
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and lo <= v <= hi
            if integer:
                ok = ok and isinstance(v, int)
            if not ok:
                kind = "an integer" if integer else "a number"
                raise _err(f"[{sec}] {k} must be {kind} in [{lo}, {hi}], got {v!r}")

        num("ce", "rho", ce["rho"], 1e-3, 0.5)
        num("ce", "runs_per_level", ce["runs_per_level"], 10, MAX_DESIGN_POINTS, True)
        num("ce", "max_levels", ce["max_levels"], 1, 1000, True)
        num("ce", "min_sd", ce["min_sd"], 0.0, 1.0)
        if ce["final_runs"] is not None:
            num("ce", "final_runs", ce["final_runs"], 1, MAX_DESIGN_POINTS, True)
        if self.method == "mc" and self.budget > MAX_DESIGN_POINTS:
            raise _err(
                f"budget {self.budget:,} is more than the {MAX_DESIGN_POINTS:,} runs one mc "
                "sample may have (one sweep of explicit points): split it over seeds"
            )
        num("search", "restarts", se["restarts"], 1, 10_000, True)
        num("search", "lr", se["lr"], 1e-6, 1.0)
        num("search", "box_sd", se["box_sd"], 0.1, 10.0)
        if se["temperature"] is not None:
            num("search", "temperature", se["temperature"], 1e-12, 1e12)
        if self.method == "search":
            if len(self.event.clauses) != 1:
                raise _err("method 'search' takes a single event clause")
            m = self.event.clauses[0].metric
            if m not in SMOOTH_METRICS:
                raise _err(
                    f"method 'search' has no smooth surrogate for {m!r} (a count or an "
                    f"indicator); searchable metrics: {', '.join(SMOOTH_METRICS)}"
                )
            if self.budget < 2 * se["restarts"]:
                raise _err(
                    f"budget {self.budget} is too small for {se['restarts']} search restarts "
                    "(at least 2 gradient steps each)"
                )
        if self.method == "ce":
            need = ce["runs_per_level"] + (ce["final_runs"] or ce["runs_per_level"])
            if self.budget < need:
                raise _err(
                    f"budget {self.budget} is below one level plus the final sample ({need} "
                    "runs): raise budget or lower [ce] runs_per_level / final_runs"
                )

    # --- derived -----------------------------------------------------------------------------
    @property
    def factor_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.perturb)

    @property
    def ce_opts(self) -> dict:
        return dict(self.ce)

    @property
    def search_opts(self) -> dict:
        return dict(self.search)

    def fixed_factors(self) -> dict:
        """Every factor held constant: plant, rta on/off, the filter preset, [fixed]."""
        out = {"plant": self.plant, "rta": self.rta != "off"}
        if self.rta != "off":
            out["rta_preset"] = self.rta
        out.update(dict(self.fixed))
        return out

    def sweep_design(self, n: int, tag: str = "", seed: int | None = None) -> SweepDesign:
        """The sweep design of n explicit points (the factor list and the engine settings)."""
        fixed = self.fixed_factors()
        factors = {k: [v] for k, v in fixed.items()}
        factors.update({p.name: [p.a] for p in self.perturb})
        return SweepDesign.from_dict(
            {
                "name": f"{self.name}{' ' + tag if tag else ''}",
                "scenario": self.scenario,
                "seed": self.seed if seed is None else seed,
                "design": "random",
                "samples": int(n),
                "block": self.block,
                "factors": factors,
                **({"chunk": self.chunk} if self.chunk else {}),
            },
            base_dir=self.base_dir,
        )

    def points(self, x: np.ndarray) -> dict:
        """Physical factor values x (n, d) -> sweep points {factor: [value] * n}."""
        n = x.shape[0]
        pts = {k: [v] * n for k, v in self.fixed_factors().items()}
        for j, p in enumerate(self.perturb):
            pts[p.name] = [float(v) for v in x[:, j]]
        return pts

    def level_seed(self, level: int) -> int:
        """A run-key seed per level (stochastic plants: fresh noise at every level)."""
        return int(np.random.SeedSequence([self.seed, 16, level]).generate_state(1)[0] >> 1)

    def fingerprint(self) -> str:
        return hashlib.sha256(self.raw.encode()).hexdigest()[:16]

    def to_json(self) -> dict:
        if self.task != "waypoint":
            return {
                "name": self.name,
                "task": self.task,
                "params": dict(self.params),
                "rta": self.rta,
                "event": str(self.event),
                "method": self.method,
                "budget": self.budget,
                "seed": self.seed,
                "perturb": {p.name: p.to_json() for p in self.perturb},
            }
        return {
            "name": self.name,
            "scenario": self.scenario,
            "plant": self.plant,
            "rta": self.rta,
            "event": str(self.event),
            "method": self.method,
            "budget": self.budget,
            "seed": self.seed,
            "perturb": {p.name: p.to_json() for p in self.perturb},
            "fixed": dict(self.fixed),
        }


def load_rare_config(path: str | Path) -> RareConfig:
    """A rare-event config from a .toml, .yaml/.yml or .json file (errors name the file)."""
    path = Path(path)
    return load_input(path, "rare-event config", lambda d: RareConfig.from_dict(d, path.parent))
