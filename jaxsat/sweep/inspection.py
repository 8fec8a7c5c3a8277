"""Inspection sweeps: a design file with ``task = "inspection"`` (docs/inspection.md).

    name = "insp"
    task = "inspection"
    plant = "sim"            # default plant (a factor may vary it)
    rta = "default"          # RTA preset of every run, or "none" (factor rta_preset varies it)
    replicates = 16
    [factors]
    planner = ["greedy", "assign"]
    n_agents = [1, 2, 3, 6]
    semi_axis_y = {min = 200.0, max = 400.0, num = 3}

Factors (``jaxsat.sweep.factors.INSPECTION_FACTORS``): planner, plant, rta_preset and every
``InspectionParams`` field by name (counts select the program, the numbers are data). Each
design point runs its replicates as one ``run_inspection_batch`` (seed: fold of the sweep's
seed and the point) and appends their rows to a CSV table at once, so an interrupted sweep
keeps every finished point and the same command resumes after the last one.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from jaxsat.sweep.design import _parse_levels
from jaxsat.sweep.factors import INSPECTION_FACTORS
from jaxsat.tasks.inspection import SUMMARY_METRICS

__all__ = ["InspectionSweep", "inspection_sweep", "main"]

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
        self.seed = d.get("seed", 0)
        self.replicates = d.get("replicates", 8)
        self.kind = d.get("design", "grid")
        for what, v, lo in (("seed", self.seed, 0), ("replicates", self.replicates, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"inspection sweep: {what} must be an integer >= {lo}, got {v!r}")
        if self.kind not in ("grid", "random"):
            raise ValueError(
                f"inspection sweep: design must be 'grid' or 'random', got {self.kind!r}"
            )
        self.samples = d.get("samples")
        if self.kind == "random" and (not isinstance(self.samples, int) or self.samples < 1):
            raise ValueError("inspection sweep: a random design needs samples (an integer >= 1)")
        factors = d.get("factors", {})
        if not isinstance(factors, dict):
            raise ValueError("inspection sweep: factors must be a mapping of factor -> levels")
        self.factors = tuple(
            (k, _parse_levels(k, v, self.kind, INSPECTION_FACTORS)) for k, v in factors.items()
        )
        self.doc = {k: d[k] for k in _KEYS if k in d}
        for p in self.points():  # every point validated before anything compiles
            self.build(p)

    def points(self) -> list[dict]:
        names = [k for k, _ in self.factors]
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
        from jaxsat.inspection import check_geometry, make_inspection_filter
        from jaxsat.plants.registry import make_plant
        from jaxsat.tasks.inspection_geometry import InspectionParams

        plant = point.get("plant", self.plant)
        rta = point.get("rta_preset", self.rta)
        rta = None if rta == "none" else rta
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


def inspection_sweep(design: InspectionSweep, policy, out, *, hl_policy=None, log=print) -> Path:
    """Run (or resume) the sweep into the CSV table `out` -> its path."""
    from jaxsat.inspection import make_planner, run_inspection_batch

    out = Path(out)
    meta = out.with_suffix(out.suffix + ".json")
    fp = design.fingerprint()
    done = set()
    if out.is_file() and meta.is_file():
        if json.loads(meta.read_text()).get("fingerprint") != fp:
            raise ValueError(f"{out} holds another sweep's results (remove it to start anew)")
        with open(out, newline="") as f:
            done = {int(r["point"]) for r in csv.DictReader(f)}
    elif out.exists():
        raise ValueError(f"{out} exists and is not this sweep's table (remove it to start anew)")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta.write_text(json.dumps({"fingerprint": fp, "design": design.doc}, indent=2))
    points = design.points()
    names = [k for k, _ in design.factors]
    cols = ["point", "replicate", *names, *SUMMARY_METRICS]
    new = not out.is_file()
    t0 = time.perf_counter()
    with open(out, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(cols)
        for i, p in enumerate(points):
            if i in done:
                continue
            plant, rta, planner, params = design.build(p)
            seed = (design.seed * 1_000_003 + i) % 2**32
            res = run_inspection_batch(
                plant,
                policy,
                make_planner(planner, hl_policy),
                params,
                rta=rta,
                runs=design.replicates,
                seed=seed,
            )
            for r in range(design.replicates):
                row = [i, r, *[p[k] for k in names]]
                w.writerow(row + [float(np.asarray(res[m])[r]) for m in SUMMARY_METRICS])
            f.flush()
            log(
                f"[{i + 1}/{len(points)}] {p}: coverage time "
                f"{float(np.mean(res['coverage_time_s'])):.1f} s "
                f"(elapsed {time.perf_counter() - t0:.0f} s)"
            )
    return out


def main(args, doc: dict) -> int:
    """``evaluate.py sweep`` of a design with task = "inspection"."""
    import jaxsat

    design = InspectionSweep(doc)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in design.name)
    out = Path(args.out) if args.out else Path("results") / f"sweep_{safe}.csv"
    if out.suffix != ".csv":
        raise ValueError(f"an inspection sweep writes a .csv table, got --out {out}")
    n = len(design.points())
    print(
        f"inspection sweep {design.name}: {n} design points x {design.replicates} "
        f"replicate(s) -> {out}",
        file=sys.stderr,
    )
    try:
        inspection_sweep(
            design, jaxsat.load_policy(args.policy), out, log=lambda s: print(s, file=sys.stderr)
        )
    except KeyboardInterrupt:
        from jaxsat.sweep.cli import report_interrupt

        return report_interrupt(out)
    print(f"wrote {out}")
    return 0
