"""Task sweeps: a design file with ``task = "<registered task>"`` (docking, multi-docking; docs/
sweeps.md "Task sweeps").

    name = "docking"
    task = "docking"
    rta = "off"                 # every run's RTA: off, a preset or a zoo filter (factor rta)
    replicates = 16             # episodes per design point
    [params]                    # task parameters held fixed (jaxsat.envs.task_params)
    max_time = 400.0
    [factors]
    rta = ["off", "docking3d-explicit-optimization"]
    f_c = [0.5, 1.0]

Factors (``task_factors(task)``): ``rta`` and every numeric or boolean field of the task's
parameter dataclass by name (its own validation applies); every factor is structure (a new
value is a new env, one compiled program per distinct point). Each design point runs its
replicates as one batch of ``jaxsat.envs.episodes.run_episodes`` (episode keys
fold_in(PRNGKey(seed), run_id)) and is one chunk of the sweep store (``jaxsat.sweep.store``,
as the inspection sweeps: manifest with the design's fingerprint and the policy's identity,
lock, atomic parts, resume after the last finished point). Columns: run_id, point,
replicate, the factors, then the episode metrics of the task with ``rta_active_fraction`` and
``mean_intervention`` (0 with the RTA off).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from jaxsat.constants import RTA_SETTINGS
from jaxsat.envs.episodes import (
    EPISODE_TASKS,
    check_policy_task,
    episode_filter,
    episode_keys_of,
    episode_metric_names,
    run_episodes,
)
from jaxsat.envs.registry import TASKS, task_params
from jaxsat.identity import policy_ref
from jaxsat.rta.zoo.registry import names
from jaxsat.sweep.design import MAX_DESIGN_POINTS, _check_int, _parse_levels
from jaxsat.sweep.factors import Factor, _kind
from jaxsat.sweep.store import MANIFEST_FORMAT, OutputError, open_store

__all__ = ["TaskSweep", "task_factors", "task_sweep", "task_metric_columns"]

_KEYS = ("name", "task", "rta", "seed", "replicates", "design", "samples", "params", "factors")


def task_factors(task: str) -> dict[str, Factor]:
    """The factors of a task sweep: rta, then the task parameters' numeric / boolean fields."""
    cls = TASKS[task].params
    rta = Factor(
        "rta",
        "choice",
        "task",
        "structure",
        "RTA: off, preset or zoo filter",
        RTA_SETTINGS + names(),
    )
    out = {"rta": rta}
    for f in dataclasses.fields(cls):
        kind = _kind(f.default)
        if kind is None or not f.init:
            continue
        out[f.name] = Factor(
            f.name, kind, "task", "structure", f"{cls.__name__}.{f.name}", (), f.name, cls
        )
    return out


def task_metric_columns(task: str) -> list[str]:
    """The metric columns of a task sweep's table."""
    return [*episode_metric_names(task), "rta_active_fraction", "mean_intervention"]


def _err(msg: str) -> ValueError:
    return ValueError(f"task sweep: {msg}")


class TaskSweep:
    """A validated task sweep design (module docstring)."""

    def __init__(self, d: dict):
        bad = set(d) - set(_KEYS)
        if bad:
            raise _err(f"unknown key(s) {sorted(bad)}; known: {', '.join(_KEYS)}")
        self.task = d.get("task")
        if self.task not in EPISODE_TASKS or self.task == "waypoint":
            raise _err(
                f"task must be one of {', '.join(t for t in EPISODE_TASKS if t != 'waypoint')} "
                f"(waypoint: the scenario sweep), got {self.task!r}"
            )
        self.name = d.get("name")
        if not isinstance(self.name, str) or not self.name.strip():
            raise _err(f"name must be a non-empty string, got {self.name!r}")
        self.table = task_factors(self.task)
        self.rta = d.get("rta", "off")
        if self.rta not in self.table["rta"].choices:
            raise _err(
                f"rta must be off, a preset or an RTA zoo filter ({', '.join(names())}), "
                f"got {self.rta!r}"
            )
        self.seed = self._int("seed", d.get("seed", 0), lo=0, hi=2**32 - 1)
        self.replicates = self._int("replicates", d.get("replicates", 16))
        self.kind = d.get("design", "grid")
        if self.kind not in ("grid", "random"):
            raise _err(f"design must be 'grid' or 'random', got {self.kind!r}")
        self.samples = d.get("samples")
        if self.kind == "random":
            if self.samples is None:
                raise _err("a random design needs samples (design points)")
            self._int("samples", self.samples, hi=MAX_DESIGN_POINTS)
        elif self.samples is not None:
            raise _err("samples is only for design = 'random'")
        params = d.get("params", {})
        if not isinstance(params, dict):
            raise _err("params must be a mapping of task parameter -> value")
        self.params = dict(params)
        factors = d.get("factors", {})
        if not isinstance(factors, dict):
            raise _err("factors must be a mapping of factor -> levels")
        for k in factors:
            if k in self.params:
                raise _err(f"{k!r} is both a fixed parameter and a factor")
        try:
            self.factors = tuple(
                (k, _parse_levels(k, v, self.kind, self.table)) for k, v in factors.items()
            )
        except ValueError as e:
            raise _err(str(e)) from None
        self.doc = {k: d[k] for k in _KEYS if k in d}
        n = len(self.points())
        if n > MAX_DESIGN_POINTS or n * self.replicates > 2**31 - 1:
            raise _err(f"{n:,} design points x {self.replicates:,} replicates is too many")
        for p in self.points():  # every point validated before anything compiles
            self.build(p)

    def _int(self, what, v, lo=1, hi=2**31 - 1):
        try:
            return _check_int(what, v, lo, hi)
        except ValueError as e:
            raise _err(str(e).replace("sweep design: ", "")) from None

    @property
    def factor_names(self) -> list[str]:
        return [k for k, _ in self.factors]

    @property
    def columns(self) -> list[str]:
        return ["run_id", "point", "replicate", *self.factor_names, *task_metric_columns(self.task)]

    @property
    def n_runs(self) -> int:
        return len(self.points()) * self.replicates

    def points(self) -> list[dict]:
        names_ = self.factor_names
        if self.kind == "grid":
            combos = itertools.product(*[lv.values for _, lv in self.factors])
            return [dict(zip(names_, c, strict=True)) for c in combos]
        rng = np.random.default_rng(self.seed)
        cols = {k: lv.sample(rng, self.samples, self.table[k].kind) for k, lv in self.factors}
        return [{k: cols[k][i] for k in names_} for i in range(self.samples)]

    def build(self, point: dict):
        """(rta setting, task parameters as sorted items) of a point, validated."""
        rta = point.get("rta", self.rta)
        p = {**self.params, **{k: v for k, v in point.items() if k != "rta"}}
        try:
            task_params(self.task, **p)
            items = tuple(sorted(p.items()))
            episode_filter(rta, self.task, items)
        except (ValueError, TypeError) as e:
            shown = ", ".join(f"{k} = {v!r}" for k, v in point.items()) or "the base point"
            raise _err(f"point ({shown}): {e}") from None
        return rta, items

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.doc, sort_keys=True).encode()).hexdigest()[:16]


def task_sweep(design: TaskSweep, policy, out=None, *, policy_name=None, log=None, banner=None):
    """Run (or resume) the sweep -> its table (pyarrow.Table sorted by run_id). out: ``*.csv``
    or ``*.parquet`` (the sweep store), None keeps the table in memory."""
    import pyarrow as pa

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    check_policy_task(policy, design.task, name=policy_name)
    points, cols, R = design.points(), design.columns, design.replicates
    metrics = task_metric_columns(design.task)
    manifest = {
        "format": MANIFEST_FORMAT,
        "task": design.task,
        "fingerprint": design.fingerprint(),
        "policy": policy_ref(policy, policy_name),
        "columns": cols,
        "chunk": R,
        "design": design.doc,
        "rta": design.rta,
    }
    store, done, parts = None, set(), []
    if out is not None:
        out = Path(out)
        store, done = open_store(out, manifest, len(points) * R, "task sweep", log)
    try:
        if banner:
            log(banner)
        t0 = time.perf_counter()
        for i, p in enumerate(points):
            ids = np.arange(i * R, (i + 1) * R, dtype=np.int64)
            missing = np.array([int(j) not in done for j in ids])
            if not missing.any():
                continue
            rta, items = design.build(p)
            res = run_episodes(
                design.task,
                policy,
                keys=episode_keys_of(design.seed, ids),
                rta=rta,
                params=dict(items),
            )
            k = int(missing.sum())
            vals = {"run_id": ids[missing], "point": np.full(k, i), "replicate": (ids % R)[missing]}
            for name in design.factor_names:
                vals[name] = [p[name]] * k
            for m in metrics:
                v = res.get(m, np.zeros(R))
                vals[m] = np.asarray(v, np.float64).reshape(-1)[missing]
            table = pa.table({c: pa.array(vals[c]) for c in cols})
            if store is None:
                parts.append(table)
            else:
                try:
                    store.write(table, i)
                except OSError as e:
                    raise OutputError(
                        f"task sweep output {out}: cannot write point {i} ({e.strerror or e}); "
                        "the runs written before are kept: rerun the same command"
                    ) from None
            done.update(int(j) for j in ids[missing])
            log(
                f"[point {i + 1}/{len(points)}, {len(done):,}/{len(points) * R:,} runs] {p}: "
                f"success rate {float(np.mean(res['success'])):.3f} "
                f"(elapsed {time.perf_counter() - t0:.0f} s)"
            )
    finally:
        if store is not None:
            store.close()
    if store is not None:
        return store.read()
    return pa.concat_tables(parts).sort_by("run_id") if parts else None
