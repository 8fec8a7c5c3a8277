"""``evaluate.py sweep``: load a design, run it, print the summary, draw the figure."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxsat.activity import doing
from jaxsat.bounds import check_sweep_bounds
from jaxsat.experiment import METRICS
from jaxsat.identity import DEFAULT_POLICY_NAME
from jaxsat.metrics import NOT_APPLICABLE
from jaxsat.sweep.design import DEFAULT_CHUNK, SweepDesign, load_design
from jaxsat.sweep.figure import runs_label, summary_figure
from jaxsat.sweep.inspection import InspectionSweep, inspection_sweep
from jaxsat.sweep.plan import plan
from jaxsat.sweep.run import run_sweep
from jaxsat.training import checkpoints


def _default_out(design: SweepDesign) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in design.name)
    return Path("results") / f"sweep_{safe}.parquet"


def report_interrupt(out) -> int:
    """Ctrl-C during a resumable job: one stderr line saying what was kept -> exit 130."""
    if sys.stderr.isatty():
        sys.stderr.write("\n")  # end the progress line
    print(
        f"evaluate.py: interrupted: finished chunks are kept in {out}; "
        "run the same command again to resume",
        file=sys.stderr,
    )
    return 130


def make_executor(args):
    """The executor the CLI flags ask for: None (this process) or a started RayExecutor."""
    address = getattr(args, "ray", None)
    if address is None:
        if getattr(args, "ray_workers", None) is not None:
            raise ValueError("--ray-workers needs --ray (a local runtime or a cluster address)")
        return None
    from jaxsat.sweep.ray_exec import RayExecutor

    ex = RayExecutor(None if address == "local" else address, workers=args.ray_workers)
    ex.start()
    print(
        f"ray: {len(ex.workers)} worker(s) ({'local runtime' if ex._started else address})",
        file=sys.stderr,
    )
    return ex


def main(args) -> int:
    """``evaluate.py sweep``: args.config, args.out, args.policy, args.chunk."""
    from jaxsat.validation import read_mapping_file

    doc = read_mapping_file(args.config, "sweep design")
    if doc.get("task") == "inspection":  # HL inspection planners (jaxsat.sweep.inspection)
        return inspection_main(args, doc)
    if doc.get("task", "waypoint") != "waypoint":  # a registered task (jaxsat.sweep.tasks)
        return task_main(args, doc)
    if getattr(args, "rta", None) == "off":
        raise ValueError(
            f"--rta off: a sweep turns its filter off with its design's factor rta = [false] "
            f"({args.config}); --rta names the preset (pure, default, robust) where it is on"
        )
    design = load_design(args.config)
    out = Path(args.out) if args.out else _default_out(design)
    preset = getattr(args, "rta", None) or "default"
    limit = getattr(args, "max_memory", None)
    check_sweep_bounds(design, args.chunk or design.chunk or DEFAULT_CHUNK, limit)
    try:
        groups = plan(design, rta_preset=preset)
    except ValueError as e:  # a factor value the run's classes refuse: name the file
        raise ValueError(f"sweep design {args.config}: {e}") from None
    policy = checkpoints.load_policy(args.policy)
    executor = make_executor(args)
    banner = (  # printed once the output is open (a refused output is one line)
        f"sweep {design.name}: {design.n_points:,} design points x {design.replicates} "
        f"replicate(s) = {design.n_runs:,} runs in {len(groups)} program(s) on "
        f"{jax.device_count()} device(s) -> {out}"
    )
    t0 = time.perf_counter()
    try:
        table = run_sweep(
            design,
            policy,
            out,
            chunk=args.chunk,
            policy_name=args.policy or DEFAULT_POLICY_NAME,
            max_chunks=getattr(args, "max_chunks", None),
            executor=executor,
            rta_preset=preset,
            max_memory=limit,
            banner=banner,
        )
    except KeyboardInterrupt:
        return report_interrupt(out)
    finally:
        if executor is not None:
            executor.shutdown()
    el = time.perf_counter() - t0
    if table is None or table.num_rows < design.n_runs:
        n = 0 if table is None else table.num_rows
        print(f"{n:,}/{design.n_runs:,} runs written to {out}", file=sys.stderr)
        return 0
    print(f"{runs_label(table.num_rows, table.num_rows)} in {out} ({el:.1f} s this session)")
    for m in METRICS:
        print(summary_line(m, table.column(m).to_numpy().astype(float)))
    # the table is complete: nothing that goes wrong while drawing changes the exit status
    try:
        with doing("drawing the summary figure"):
            fig = summary_figure(table, design, out.with_name(out.stem + "_summary.png"))
    except Exception as e:  # noqa: BLE001 - any drawing failure is reported, never fatal
        reason = " ".join(f"{type(e).__name__}: {e}".split())
        print(f"evaluate.py: warning: summary figure not written: {reason}", file=sys.stderr)
    else:
        if fig is not None:
            print(f"wrote {fig}")
    bad = nonfinite_counts(table)
    if bad:
        shown = ", ".join(f"{m} in {k:,}/{table.num_rows:,} runs" for m, k in bad.items())
        print(f"evaluate.py: error: non-finite results ({out}): {shown}", file=sys.stderr)
        return 3
    return 0


def not_applicable(metric: str, v: np.ndarray) -> np.ndarray:
    """Values that mean "not applicable" rather than failed: a lone agent's separations (+inf;
    ``jaxsat.metrics.NOT_APPLICABLE``)."""
    if metric in NOT_APPLICABLE:
        return np.isposinf(v)
    return np.zeros(v.shape, bool)


def summary_line(metric: str, v: np.ndarray) -> str:
    """Mean, SD, min and max of a metric over its finite values, and how many runs those are."""
    ok = np.isfinite(v)
    f = v[ok]
    if f.size:
        return (
            f"{metric:>24}: mean {f.mean():12.4f}  sd {f.std():10.4f}  min {f.min():12.4f}  "
            f"max {f.max():12.4f}  ({runs_label(f.size, v.size)})"
        )
    kinds = [("nan", np.isnan(v)), ("inf", np.isposinf(v)), ("-inf", np.isneginf(v))]
    parts = ", ".join(f"{int(w.sum()):,} {name}" for name, w in kinds if w.any()) or "no runs"
    na = " (not applicable)" if v.size and not_applicable(metric, v).all() else ""
    return f"{metric:>24}: no finite value ({parts}){na}"


def nonfinite_counts(table) -> dict[str, int]:
    """{metric: runs where it is NaN or infinite}, leaving out "not applicable" values."""
    out = {}
    for m in METRICS:
        v = table.column(m).to_numpy().astype(float)
        k = int((~np.isfinite(v) & ~not_applicable(m, v)).sum())
        if k:
            out[m] = k
    return out


def inspection_main(args, doc: dict) -> int:
    """``evaluate.py sweep`` of a design with task = "inspection"."""
    for flag, given in (
        ("--chunk", getattr(args, "chunk", None) is not None),
        ("--rta", getattr(args, "rta", None) is not None),
        ("--max-memory", getattr(args, "max_memory", None) is not None),
    ):
        if given:
            raise ValueError(
                f"{flag} does not apply to an inspection sweep ({args.config}: task = "
                "'inspection'): its chunk is one design point, with the design's rta (and no "
                "memory estimate); drop it"
            )
    design = InspectionSweep(doc)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in design.name)
    out = Path(args.out) if args.out else Path("results") / f"sweep_{safe}.csv"
    if out.suffix not in (".csv", ".parquet"):
        raise ValueError(f"an inspection sweep writes a .csv or .parquet table, got --out {out}")
    policy = checkpoints.load_policy(args.policy)
    n = len(design.points())
    banner = (  # logged once the output is open and checked (a refused one is one line)
        f"inspection sweep {design.name}: {n} design points x {design.replicates} "
        f"replicate(s) -> {out}"
    )
    name = args.policy or DEFAULT_POLICY_NAME
    executor = make_executor(args)  # a bad --ray fails before any output
    try:
        inspection_sweep(design, policy, out, policy_name=name, banner=banner, executor=executor)
    except KeyboardInterrupt:
        return report_interrupt(out)
    finally:
        if executor is not None:
            executor.shutdown()
    print(f"wrote {out}")
    return 0


def task_main(args, doc: dict) -> int:
    """``evaluate.py sweep`` of a design with task = a registered task (docking, ...)."""
    from jaxsat.cli.task import default_policy
    from jaxsat.sweep.tasks import TaskSweep, task_metric_columns, task_sweep

    for flag, given in (
        ("--chunk", getattr(args, "chunk", None) is not None),
        ("--rta", getattr(args, "rta", None) is not None),
        ("--max-memory", getattr(args, "max_memory", None) is not None),
        ("--ray", getattr(args, "ray", None) is not None),
    ):
        if given:
            raise ValueError(
                f"{flag} does not apply to a task sweep ({args.config}: task = "
                f"{doc.get('task')!r}): its chunk is one design point and its RTA the design's "
                "rta key or factor; drop it"
            )
    try:
        design = TaskSweep(doc)
    except ValueError as e:
        raise ValueError(f"sweep design {args.config}: {e}") from None
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in design.name)
    out = Path(args.out) if args.out else Path("results") / f"sweep_{safe}.parquet"
    if out.suffix not in (".csv", ".parquet"):
        raise ValueError(f"a task sweep writes a .csv or .parquet table, got --out {out}")
    name = default_policy(design.task, args.policy)
    policy = checkpoints.load_policy(name)
    banner = (
        f"task sweep {design.name} ({design.task}): {len(design.points())} design points x "
        f"{design.replicates} episode(s) -> {out}"
    )
    t0 = time.perf_counter()
    try:
        table = task_sweep(design, policy, out, policy_name=name, banner=banner)
    except KeyboardInterrupt:
        return report_interrupt(out)
    print(
        f"{runs_label(table.num_rows, table.num_rows)} in {out} ({time.perf_counter() - t0:.1f} s)"
    )
    for m in task_metric_columns(design.task):
        print(summary_line(m, table.column(m).to_numpy().astype(float)))
    return 0
