"""Inspection sweeps: a design file with ``task = "inspection"`` (docs/inspection.md).

    name = "insp"
    task = "inspection"
    plant = "sim"            # default plant (a factor may vary it)
    rta = "default"          # RTA preset of every run, or "off" (factor rta_preset varies it)
    replicates = 16
    [factors]
    planner = ["greedy", "assign"]
    n_agents = [1, 2, 3, 6]
    semi_axis_y = {min = 200.0, max = 400.0, num = 3}

Factors (``jaxsat.sweep.factors.INSPECTION_FACTORS``): planner, plant, rta_preset and every
``InspectionParams`` field by name (counts select the program, the numbers are data). Each
design point runs its replicates as one ``run_inspection_batch`` (seed: fold of the sweep's
seed and the point) and is one chunk of the sweep store (``jaxsat.sweep.store``, the one every
sweep writes): run ids ``point * replicates + replicate``, a manifest (design fingerprint, the
LL policy's and, with the ppo planner, the HL planner's identity), an exclusive lock, atomic
Parquet parts or fsynced CSV rows, a torn last line dropped on resume; the same command
resumes after the last finished point. Points run in this process or, with ``--ray``, as Ray
tasks (``jaxsat.sweep.ray_exec.RayExecutor``: this process stays the single writer).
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

from jaxsat.identity import check_same_policy, policy_ref
from jaxsat.inspection.geometry import InspectionParams
from jaxsat.inspection.runner import (
    check_geometry,
    make_inspection_filter,
    make_planner,
    run_inspection_batch,
)
from jaxsat.inspection.task import SUMMARY_METRICS
from jaxsat.plants.registry import make_plant
from jaxsat.sweep.design import MAX_DESIGN_POINTS, _check_int, _parse_levels
from jaxsat.sweep.factors import INSPECTION_FACTORS
from jaxsat.sweep.store import (
    MANIFEST_FORMAT,
    OutputError,
    _column_types,
    open_store,
)

__all__ = ["InspectionSweep", "inspection_sweep", "planner_ref"]

_KEYS = ("name", "task", "plant", "rta", "seed", "replicates", "design", "samples", "factors")


class InspectionSweep:
    """A validated inspection sweep design (module docstring)."""

    def __init__(self, d: dict):
        bad = set(d) - set(_KEYS)
        if bad:
            raise ValueError(
                f"inspection sweep: unknown key(s) {sorted(bad)}; known: {', '.join(_KEYS)}"
            )
        self.name = d.get("name")
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(
                f"inspection sweep: name must be a non-empty string, got {self.name!r}"
            )
        self.plant = d.get("plant", "sim")
        self.rta = d.get("rta", "default")
        self.seed = _int("seed", d.get("seed", 0), lo=0, hi=2**32 - 1)
        self.replicates = _int("replicates", d.get("replicates", 8))
        self.kind = d.get("design", "grid")
        if self.kind not in ("grid", "random"):
            raise ValueError(
                f"inspection sweep: design must be 'grid' or 'random', got {self.kind!r}"
            )
        self.samples = d.get("samples")
        if self.kind == "random":
            if self.samples is None:
                raise ValueError("inspection sweep: a random design needs samples (design points)")
            _int("samples", self.samples, hi=MAX_DESIGN_POINTS)
        elif self.samples is not None:
            raise ValueError("inspection sweep: samples is only for design = 'random'")
        factors = d.get("factors", {})
        if not isinstance(factors, dict):
            raise ValueError("inspection sweep: factors must be a mapping of factor -> levels")
        self.factors = tuple(
            (k, _parse_levels(k, v, self.kind, INSPECTION_FACTORS)) for k, v in factors.items()
        )
        self.doc = {k: d[k] for k in _KEYS if k in d}
        n = len(self.points())
        if n > MAX_DESIGN_POINTS or n * self.replicates > 2**31 - 1:
            raise ValueError(
                f"inspection sweep: {n:,} design points x {self.replicates:,} replicates is "
                f"more than a sweep holds ({MAX_DESIGN_POINTS:,} points, 2^31 - 1 run ids)"
            )
        for p in self.points():  # every point validated before anything compiles
            self.build(p)

    @property
    def factor_names(self) -> list[str]:
        return [k for k, _ in self.factors]

    @property
    def columns(self) -> list[str]:
        """The table's columns: run id, point, replicate, the factors, the run metrics."""
        return ["run_id", "point", "replicate", *self.factor_names, *SUMMARY_METRICS]

    def points(self) -> list[dict]:
        names = self.factor_names
        if self.kind == "grid":
            combos = itertools.product(*[lv.values for _, lv in self.factors])
            return [dict(zip(names, c, strict=True)) for c in combos]
        rng = np.random.default_rng(self.seed)
        cols = {
            k: lv.sample(rng, self.samples, INSPECTION_FACTORS[k].kind) for k, lv in self.factors
        }
        return [{k: cols[k][i] for k in names} for i in range(self.samples)]

    def build(self, point: dict):
        """(plant name, rta preset or None, planner name, InspectionParams) of a point."""

        plant = point.get("plant", self.plant)
        rta = point.get("rta_preset", self.rta)
        rta = None if rta == "off" else rta
        fields = {k: v for k, v in point.items() if k not in ("planner", "plant", "rta_preset")}
        try:
            params = InspectionParams(**fields)
            check_geometry(params, make_inspection_filter(make_plant(plant), rta))
        except ValueError as e:
            shown = ", ".join(f"{k} = {v!r}" for k, v in point.items())
            raise ValueError(f"inspection sweep point ({shown}): {e}") from None
        return plant, rta, point.get("planner", "greedy"), params

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.doc, sort_keys=True).encode()).hexdigest()[:16]


def _int(what, v, lo=1, hi=2**31 - 1):
    try:
        return _check_int(what, v, lo, hi)
    except ValueError as e:
        raise ValueError(str(e).replace("sweep design:", "inspection sweep:")) from None


def planner_ref(name: str | None, planner) -> dict:
    """The HL planner's identity: SHA-256 of its weights (name, dtype, shape, bytes) and its
    keep-out radius (``jaxsat.identity`` record)."""
    import jax

    h = hashlib.sha256()
    for path, a in jax.tree_util.tree_flatten_with_path(planner.params)[0]:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(f"{jax.tree_util.keystr(path)}:{a.dtype.str}:{a.shape}\0".encode() + a.tobytes())
    h.update(repr(float(planner.keep_out)).encode())
    return {"name": name or "hl_ppo", "digest": h.hexdigest()}


@dataclasses.dataclass(kw_only=True)
class PointJob:
    """One design point to compute (the executor interface of ``jaxsat.sweep.run``): group 0
    (one shared payload: ``run_point`` and the policies), seq the point's index, args the
    point's (plant, rta, planner, params, runs, seed), missing which replicates to write."""

    group: int
    seq: int
    shared: tuple
    args: tuple
    missing: np.ndarray
    point: dict


def run_point(policy, hl, plant, rta, planner, params, runs: int, seed: int) -> dict:
    """One design point's replicates as one batched program -> {metric: (runs,) float64}."""

    pl = hl if planner == "ppo" else make_planner(planner)
    res = run_inspection_batch(plant, policy, pl, params, rta=rta, runs=runs, seed=seed)
    return {m: np.asarray(res[m], np.float64).reshape(-1) for m in SUMMARY_METRICS}


class _InProcess:
    """The points computed in order in this process."""

    @staticmethod
    def map(jobs):
        for job in jobs:
            fn, const = job.shared
            yield job, fn(*const, *job.args)


def inspection_sweep(
    design: InspectionSweep,
    policy,
    out=None,
    *,
    hl_policy=None,
    policy_name: str | None = None,
    log=None,
    banner: str | None = None,
    executor=None,
):
    """Run (or resume) the sweep -> its table (pyarrow.Table sorted by run_id).

    out: ``*.csv`` or ``*.parquet`` (the sweep store), None keeps the table in memory.
    policy: the LL policy; policy_name its name (recorded beside its digest: a resume under
    a policy of another digest is refused); hl_policy: the ppo planner's folder (default the
    shipped hl_ppo; recorded and checked the same way when a point uses it). banner: a line
    to log once the output is open and checked (before any compute). executor: None (this
    process) or a ``jaxsat.sweep.ray_exec.RayExecutor`` (points as Ray tasks, written here as
    they arrive)."""
    import pyarrow as pa

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    points = design.points()
    names, cols, R = design.factor_names, design.columns, design.replicates
    planners = {p.get("planner", "greedy") for p in points}
    hl = make_planner("ppo", hl_policy) if "ppo" in planners else None
    manifest = {
        "format": MANIFEST_FORMAT,
        "task": "inspection",
        "fingerprint": design.fingerprint(),
        "policy": policy_ref(policy, policy_name),
        "hl_policy": None if hl is None else planner_ref(hl_policy, hl),
        "columns": cols,
        "chunk": R,
        "design": design.doc,
        "rta_preset": design.rta,
    }
    store, done, parts = None, set(), []
    if out is not None:
        out = Path(out)
        store, done = open_store(out, manifest, len(points) * R, "inspection sweep", log)
    try:
        if store is not None:
            old = json.loads(store.manifest_path.read_text()).get("hl_policy")
            if old is not None or manifest["hl_policy"] is not None:
                check_same_policy(
                    f"inspection sweep output {out} (its HL planner)", old, manifest["hl_policy"]
                )
        if banner:
            log(banner)
        types = _column_types(cols)
        t0 = time.perf_counter()
        shared = (run_point, (policy, hl))

        def jobs():
            for i, p in enumerate(points):
                ids = np.arange(i * R, (i + 1) * R, dtype=np.int64)
                missing = np.array([int(j) not in done for j in ids])
                if missing.any():
                    plant, rta, planner, params = design.build(p)
                    seed = (design.seed * 1_000_003 + i) % 2**32
                    args = (plant, rta, planner, params, R, seed)
                    yield PointJob(
                        group=0, seq=i, shared=shared, args=args, missing=missing, point=p
                    )

        for job, res in (executor or _InProcess()).map(jobs()):
            i, missing = job.seq, job.missing
            ids = np.arange(i * R, (i + 1) * R, dtype=np.int64)
            vals = {"run_id": ids[missing], "point": np.full(int(missing.sum()), i)}
            vals["replicate"] = (ids % R)[missing]
            for name in names:
                vals[name] = [job.point[name]] * int(missing.sum())
            for m in SUMMARY_METRICS:
                vals[m] = np.asarray(res[m], np.float64).reshape(-1)[missing]
            table = pa.table({c: pa.array(vals[c], type=types.get(c)) for c in cols})
            if store is None:
                parts.append(table)
            else:
                try:
                    store.write(table, i)
                except OSError as e:
                    raise OutputError(
                        f"inspection sweep output {out}: cannot write point {i} "
                        f"({e.strerror or e}); the {len(done):,} runs written before are "
                        "kept: make room or fix the permissions and rerun the same command"
                    ) from None
            done.update(int(j) for j in ids[missing])
            log(
                f"[point {i + 1}/{len(points)}, {len(done):,}/{len(points) * R:,} runs] "
                f"{job.point}: coverage time {float(np.mean(res['coverage_time_s'])):.1f} s "
                f"(elapsed {time.perf_counter() - t0:.0f} s)"
            )
    finally:
        if store is not None:
            store.close()
    if store is not None:
        return store.read()
    return pa.concat_tables(parts).sort_by("run_id") if parts else None
