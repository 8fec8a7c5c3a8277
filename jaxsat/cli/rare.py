"""``evaluate.py rare CONFIG [--json OUT] [--figure PNG] [--out DIR]``."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from jaxsat.rare.config import load_rare_config
from jaxsat.rare.engine import run_rare
from jaxsat.validation import jsonable


def _default_out(name: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    return Path("results") / f"rare_{safe}"


def format_summary(s: dict) -> str:
    """A few lines for the terminal."""
    if s["method"] == "search":
        worst = ", ".join(f"{k} = {v:.6g}" for k, v in s["worst"].items())
        return "\n".join(
            [
                f"search: worst {s['metric']} ({s['direction']}) = {s['worst_metric']:.6g} at "
                f"{worst}",
                f"  gradient search {s['gradient_runs']:,} runs ({s['restarts']} restarts x "
                f"{s['steps']} steps) + {s['restarts']} re-runs; random search "
                f"{s['random_search_runs']:,} runs: worst {s['random_search_worst']:.6g}",
                f"  event {s['event']}: {'reached' if s['worst_in_event'] else 'not reached'}"
                " at the worst case",
            ]
        )
    lo, hi = s["ci95"]
    lines = [
        f"{s['method']}: P({s['event']}) = {s['p']:.4g}, 95% interval [{lo:.4g}, {hi:.4g}], "
        f"{s['runs']:,} runs, {s['events']:,} event runs, ESS {s['ess']:.1f}"
    ]
    for lv in s.get("levels", []) if s["method"] == "ce" else []:
        lines.append(
            f"  level {lv['level']}: {lv['runs']:,} runs, level {lv['gamma']:.6g}, "
            f"{lv['elite']:,} elite, {lv['events']:,} events"
        )
    if s["method"] == "ce":
        lines.append(f"  final: {s['final']['runs']:,} runs ({s['stop']})")
    if s.get("warning"):
        lines.append(f"  warning: {s['warning']}")
    return "\n".join(lines)


def main(args) -> int:
    """``evaluate.py rare``: args.config, args.json, args.figure, args.out, args.policy,
    args.ray / args.ray_workers (the sweep engine's chunks as Ray tasks)."""
    from jaxsat.bounds import check_sweep_bounds
    from jaxsat.cli.output import check_file_target
    from jaxsat.cli.sweep import make_executor, report_interrupt
    from jaxsat.identity import DEFAULT_POLICY_NAME
    from jaxsat.sweep.plan import plan
    from jaxsat.training.checkpoints import load_policy

    cfg = load_rare_config(args.config)
    overwrite = getattr(args, "overwrite", False)
    check_file_target(args.json, overwrite, "--json")  # a folder, an existing file: refused
    check_file_target(args.figure, overwrite, "--figure")
    if args.out not in (None, "-") and Path(args.out).exists() and not Path(args.out).is_dir():
        raise ValueError(f"--out {args.out} is a file; the results directory must be a folder")
    if cfg.task == "waypoint":
        # every factor value at the perturbations' centres, validated before any output
        try:
            centre = cfg.points(np.array([[p.a for p in cfg.perturb]], np.float64))
            plan(cfg.sweep_design(1), centre)
        except ValueError as e:
            raise ValueError(f"rare-event config {args.config}: {e}") from None
        ce = cfg.ce_opts  # the largest single sweep of the method: bounds before any output
        stage = {
            "mc": cfg.budget,
            "ce": max(ce["runs_per_level"], ce["final_runs"] or 0),
        }.get(cfg.method, cfg.search_opts["restarts"])
        check_sweep_bounds(
            cfg.sweep_design(stage), cfg.chunk or cfg.block, getattr(args, "max_memory", None)
        )
        name = args.policy or DEFAULT_POLICY_NAME
    else:  # a task's episodes (docking): its shipped policy or --policy
        from jaxsat.cli.task import default_policy

        name = default_policy(cfg.task, args.policy)
    out = None if args.out == "-" else Path(args.out) if args.out else _default_out(cfg.name)
    policy = load_policy(name)
    if cfg.task != "waypoint":
        from jaxsat.envs.episodes import check_policy_task

        check_policy_task(policy, cfg.task, name=name)
    executor = make_executor(args)  # a bad --ray fails before any output
    banner = (  # printed once the results directory is open (a refused one is one line)
        f"rare {cfg.name}: method {cfg.method}, event {cfg.event}, budget {cfg.budget:,} runs, "
        f"factors {', '.join(cfg.factor_names)} -> {out or 'memory'}"
    )
    t0 = time.perf_counter()
    try:
        res = run_rare(
            cfg,
            policy,
            out,
            policy_name=name,
            executor=executor,
            max_memory=getattr(args, "max_memory", None),
            banner=banner,
        )
    except KeyboardInterrupt:
        return report_interrupt(out)
    finally:
        if executor is not None:
            executor.shutdown()
    s = res.summary
    s["seconds"] = time.perf_counter() - t0
    print(format_summary(s))
    if args.json:
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(jsonable(s), indent=2, allow_nan=False))
        print(f"wrote {p}")
    if args.figure:
        from jaxsat.rare.figure import rare_figure

        try:
            print(f"wrote {rare_figure(res, args.figure, policy)}")
        except Exception as e:  # noqa: BLE001 - a drawing failure never changes the result
            reason = " ".join(f"{type(e).__name__}: {e}".split())
            print(f"evaluate.py: warning: figure not written: {reason}", file=sys.stderr)
    if s.get("nonfinite"):
        print(
            f"evaluate.py: error: non-finite event metric in {s['nonfinite']:,} runs",
            file=sys.stderr,
        )
        return 3
    return 0
