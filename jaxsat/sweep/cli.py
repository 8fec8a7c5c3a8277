"""``evaluate.py sweep``: load a design, run it, print the summary, draw the figure."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxsat.experiment import METRICS
from jaxsat.sweep.design import SweepDesign, load_design
from jaxsat.sweep.figure import summary_figure
from jaxsat.sweep.plan import plan
from jaxsat.sweep.run import run_sweep
from jaxsat.sweep.store import _policy_fingerprint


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
