"""evaluate.py inspection: HL planners on the multi-agent inspection task (SPEC section 9).

    evaluate.py inspection --planner greedy assign ppo --plants cw sim cps --runs 64 --json OUT

Writes results/<time>-inspection/ (results.json {planner: {plant: metrics}}, results.csv,
tables.txt, figures/, manifest.json). Tables: per plant the planners side by side, and per
planner the plants side by side with the CPS / SIM ratios (Lei25: coverage and distance hold
across fidelity, time degrades).
"""

from __future__ import annotations

import time

from jaxsat.cli.common import (
    _argv_line,
    _folder,
    _positive_int,
    _rerun_hint,
    _State,
    write_run_results,
)
from jaxsat.cli.output import check_file_target, make_manifest, update_latest, write_manifest
from jaxsat.constants import RTA_SETTINGS
from jaxsat.inspection.planners import PLANNER_NAMES
from jaxsat.metrics import format_cell
from jaxsat.plants.registry import PLANT_NAMES
from jaxsat.sweep.inspection import planner_ref

__all__ = ["add_inspection_parser", "cmd_inspection", "format_inspection_tables"]

#: Table rows: metric, label, format.
_ROWS = (
    ("coverage", "coverage (mean)", "{:.3f}"),
    ("coverage_min", "coverage (min)", "{:.3f}"),
    ("coverage_time_s", "coverage time s", "{:.1f}"),
    ("coverage_time_s_max", "coverage time s (max)", "{:.1f}"),
    ("distance_m", "distance m", "{:.1f}"),
    ("delta_v", "delta-v m/s", "{:.2f}"),
    ("min_separation_m_min", "min agent-agent m", "{:.1f}"),
    ("min_chief_distance_m_min", "min agent-chief m", "{:.1f}"),
    ("max_speed_max", "max speed m/s", "{:.2f}"),
    ("rta_active_fraction", "RTA active frac", "{:.3f}"),
    ("idle_time_s", "idle time s / agent", "{:.1f}"),
    ("decisions", "decisions", "{:.1f}"),
    ("timeouts", "timeouts", "{:.2f}"),
)
_RATIO = ("coverage", "coverage_time_s", "distance_m", "delta_v")


def _cell(m: dict, name: str, fmt: str) -> str:
    base = name[: -len("_min")] if name.endswith("_min") else name
    base = base[: -len("_max")] if base.endswith("_max") else base
    if base != name:  # a run extreme: no SD
        if base in (m.get("not_applicable") or ()):
            return "n/a"
        v = m.get(name)
        return "-" if v is None else fmt.format(v)
    return format_cell(m, name, fmt)


def _table(head: str, cols: dict, label_of) -> str:
    names = list(cols)
    w = 22
    lines = [head, f"{'metric':<24}|" + "|".join(f"{label_of(n):>{w}}" for n in names)]
    lines.append("-" * len(lines[1]))
    for name, label, fmt in _ROWS:
        lines.append(f"{label:<24}|" + "|".join(f"{_cell(cols[n], name, fmt):>{w}}" for n in names))
    runs = ", ".join(f"{label_of(n)}: {cols[n]['runs']}" for n in names)
    lines.append(f"(runs per column: {runs})")
    return "\n".join(lines)


def format_inspection_tables(results: dict) -> str:
    """Per plant the planners beside each other; per planner the plants (with CPS / SIM)."""
    out = []
    plants = list(dict.fromkeys(p for cols in results.values() for p in cols))
    for plant in plants:
        cols = {pl: results[pl][plant] for pl in results if plant in results[pl]}
        out.append(_table(f"== inspection on the {plant.upper()} plant ==", cols, str))
    for pl, cols in results.items():
        if len(cols) < 2:
            continue
        text = _table(f"== planner {pl}: plants side by side ==", cols, str.upper)
        if "sim" in cols and "cps" in cols:
            ratios = []
            for k in _RATIO:
                a, b = cols["cps"].get(k), cols["sim"].get(k)
                ratios.append(f"{k} x{a / b:.2f}" if a is not None and b else f"{k} -")
            text += "\nCPS / SIM: " + ", ".join(ratios)
        out.append(text)
    return "\n\n".join(out)


def cmd_inspection(args) -> int:
    check_file_target(args.json, args.overwrite)
    from jaxsat.inspection.geometry import InspectionParams

    ax, ay, az = args.semi_axes
    params = InspectionParams(
        n_points=args.points, n_agents=args.agents, semi_axis_x=ax, semi_axis_y=ay, semi_axis_z=az
    )  # bad values fail here, before anything compiles
    from jaxsat.inspection.runner import (
        check_geometry,
        make_inspection_filter,
        make_planner,
        run_inspection_batch,
        summarize_inspection,
    )
    from jaxsat.plants.registry import make_plant
    from jaxsat.report.inspection_figures import (
        coverage_band,
        plot_coverage_compare,
        plot_inspection,
    )
    from jaxsat.training.checkpoints import load_policy

    policy = load_policy(args.policy)
    planners = {n: make_planner(n, args.hl_policy) for n in args.planner}
    rta_name = None if args.rta == "off" else args.rta
    for p in args.plants:
        check_geometry(params, make_inspection_filter(make_plant(p), rta_name))
    out, root = _folder(args, "inspection")
    write_manifest(
        out,
        make_manifest(
            command=_argv_line(args),
            argv=args._argv,
            policy=(args.policy, policy),
            seeds={"monte_carlo": args.seed},
            plants={p: repr(make_plant(p)) for p in args.plants},
            extra={
                "planners": list(args.planner),
                "hl_policy": args.hl_policy or "hl_ppo (shipped)",
                "hl_policy_identity": (
                    planner_ref(args.hl_policy, planners["ppo"]) if "ppo" in planners else None
                ),
                "runs": args.runs,
                "rta": args.rta,
                "inspection": {k: getattr(params, k) for k in ("n_points", "n_agents")}
                | {"semi_axes": [ax, ay, az]},
            },
        ),
    )
    if root is not None:
        update_latest(root, out)
    _State.set(kept=f"manifest in {out}", resume=_rerun_hint(args))
    results: dict = {n: {} for n in planners}
    curves: dict = {p: {} for p in args.plants}
    t_start = time.perf_counter()
    total, k = len(planners) * len(args.plants), 0
    for plant_name in args.plants:
        plant = make_plant(plant_name)
        rta = make_inspection_filter(plant, rta_name)
        for name, planner in planners.items():
            k += 1
            t0 = time.perf_counter()
            res = run_inspection_batch(
                plant, policy, planner, params, rta=rta, runs=args.runs, seed=args.seed
            )
            m = summarize_inspection(res)
            results[name][plant_name] = m
            el = time.perf_counter() - t0
            if not args.no_figures:
                fig = run_inspection_batch(
                    plant,
                    policy,
                    planner,
                    params,
                    rta=rta,
                    runs=min(args.runs, args.figure_runs),
                    seed=args.seed,
                    trajectory=True,
                )
                r_c = rta.params.r_c if rta is not None else None
                plot_inspection(
                    fig,
                    out / "figures" / f"inspection_{name}_{plant_name}.png",
                    title=f"inspection, planner {name}, {plant_name.upper()} plant, RTA {args.rta}",
                    **({} if r_c is None else {"r_c": float(r_c)}),
                )
                curves[plant_name][name] = coverage_band(fig)
            print(
                f"[{k}/{total}] {name} on {plant_name}: {args.runs} run(s) in {el:.1f} s: "
                f"coverage min {m['coverage_min']:.3f}, coverage time "
                f"{m['coverage_time_s']:.1f} s (elapsed {time.perf_counter() - t_start:.0f} s)",
                flush=True,
            )
            _State.set(kept=f"{k}/{total} jobs done; manifest and figures in {out}")
    if not args.no_figures:
        for plant_name, cv in curves.items():
            plot_coverage_compare(
                cv,
                out / "figures" / f"coverage_{plant_name}.png",
                title=f"coverage vs time over {min(args.runs, args.figure_runs)} runs, "
                f"{plant_name.upper()} plant",
            )
    tables = format_inspection_tables(results)
    return write_run_results(out, root, args, results, tables, t_start)


def _float_range(name, lo, hi):
    import argparse

    def parse(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be in [{lo:g}, {hi:g}], got {v:g}")
        return v

    return parse


def add_inspection_parser(sub, common) -> None:
    """The inspection subcommand on evaluate.py's subparsers (`common` adds the shared
    --policy/--seed/--json/--overwrite/--out/--results-root/--figure-runs options)."""
    p = sub.add_parser(
        "inspection",
        help="HL planners on the multi-agent inspection task (SPEC section 9)",
        description="Hierarchical multi-agent inspection: HL planners (greedy, assignment, "
        "trained PPO) over the LL policy, the RTA and each plant; coverage, time to full "
        "coverage, distance, delta-v, separations (docs/inspection.md).",
    )
    common(p)
    p.add_argument(
        "--planner",
        nargs="+",
        choices=PLANNER_NAMES,
        default=list(PLANNER_NAMES),
        help="HL planners (default all three)",
    )
    p.add_argument(
        "--plants",
        nargs="+",
        choices=PLANT_NAMES,
        default=["cw", "sim"],
        help="plants (default cw sim)",
    )
    p.add_argument(
        "--runs",
        type=_positive_int("--runs"),
        default=16,
        help="Monte Carlo runs (random starts) per planner and plant (default 16)",
    )
    p.add_argument("--agents", type=int, default=3, help="deputies, 1-6 (default 3)")
    p.add_argument("--points", type=int, default=20, help="inspection points (default 20)")
    p.add_argument(
        "--semi-axes",
        type=_float_range("--semi-axes", 1.0, 1e5),
        nargs=3,
        default=[200.0, 300.0, 200.0],
        metavar=("AX", "AY", "AZ"),
        help="ellipsoid semi-axes, m (default 200 300 200)",
    )
    p.add_argument(
        "--rta",
        choices=RTA_SETTINGS,
        default="default",
        help="RTA filter preset, or none (default: default)",
    )
    p.add_argument(
        "--hl-policy",
        default=None,
        metavar="DIR",
        help="trained HL planner folder for --planner ppo (default: the shipped "
        "hl_ppo; train.py hl --export DIR makes one)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(fn=cmd_inspection)
