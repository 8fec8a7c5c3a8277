"""evaluate.py baseline, scenario, sweep and rare: the commands beside run, and their options."""

from __future__ import annotations

import math
import time
from pathlib import Path

from jaxsat.activity import doing
from jaxsat.cli.common import (
    _argv_line,
    _folder,
    _nonfinite_exit,
    _positive_int,
    _rerun_hint,
    _State,
    _write_json,
    _write_results_csv,
    max_memory,
)
from jaxsat.cli.output import (
    check_file_target,
    make_manifest,
    shown,
    shown_in,
    update_latest,
    write_manifest,
)
from jaxsat.cli.task import rta_value
from jaxsat.constants import RTA_SETTINGS
from jaxsat.identity import DEFAULT_POLICY_NAME, policy_ref


def _num(v, sig=4) -> str:
    """3-4 significant digits without scientific notation for ordinary magnitudes."""
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    a = abs(v)
    if a >= 10**sig:
        return f"{v:.0f}"
    if a != 0 and a < 1e-3:
        return f"{v:.2e}"
    s = f"{v:.{sig}g}"
    return s


def cmd_baseline(args) -> int:
    check_file_target(args.json, args.overwrite)
    from jaxsat.baseline import exp1_legs, format_baseline, run_baseline
    from jaxsat.training.checkpoints import load_policy

    policy = load_policy(args.policy)
    from jaxsat.bounds import BASELINE_TRIAL_BYTES, check_memory

    need = args.trials * BASELINE_TRIAL_BYTES
    check_memory(f"baseline --trials {args.trials:,}", need, max_memory(args), "lower --trials")
    t0 = time.perf_counter()
    res = run_baseline(policy, trials=args.trials, seed=args.seed)
    legs = exp1_legs(policy)
    res["exp1_legs"] = legs
    res["policy"] = policy_ref(policy, args.policy or DEFAULT_POLICY_NAME)
    print(format_baseline(res))
    print(
        f"Exp-1 legs (-200 -> 300 -> -300 m along x, CW, 10 m acceptance): "
        f"{legs['targets_reached']}/{len(legs['legs'])} targets, {legs['time_s']:.0f} s, "
        f"peak speed {legs['peak_speed']:.2f} m/s"
    )
    print(f"({args.trials} episodes in {time.perf_counter() - t0:.1f} s)")
    if args.json:
        _write_json(args.json, res)
        print(f"wrote {args.json}")
    return 0


#: Rows of the scenario table: metric, label, how targets are shown.
_SCENARIO_ROWS = (
    ("targets_reached", "targets reached"),
    ("time_s", "time s"),
    ("distance_m", "distance m"),
    ("delta_v", "delta-v m/s"),
    ("min_separation_m", "min agent-agent m"),
    ("min_chief_distance_m", "min agent-chief m"),
    ("max_speed", "max speed m/s"),
    ("min_separation_certified_m", "certified min agent-agent m"),
    ("min_chief_distance_certified_m", "certified min agent-chief m"),
    ("max_speed_certified", "certified max speed m/s"),
    ("rta_active_fraction", "RTA active fraction"),
    ("mean_intervention", "mean intervention N"),
)


def format_scenario_table(summary: dict, scenario) -> str:
    """The scenario command's table: mean, sd, min, max per metric; targets as k/N."""
    total = scenario.total_targets
    na = set(summary.get("not_applicable") or ())
    rows = [("metric", "mean", "sd", "min", "max", "runs")]
    for name, label in _SCENARIO_ROWS:
        if name not in summary:
            continue
        n_bad = summary.get(f"{name}_nonfinite") or 0
        runs = f"{summary.get(f'{name}_runs', summary['runs'])}/{summary['runs']}"
        if name in na:
            rows.append((label, "n/a", "", "", "", "(one agent)"))
            continue
        vals = [summary.get(name), summary.get(f"{name}_sd")]
        vals += [summary.get(f"{name}_min"), summary.get(f"{name}_max")]
        if name == "targets_reached":
            cells = [f"{_num(v)}/{total}" if v is not None else "-" for v in vals[:1]]
            cells += [_num(vals[1])]
            cells += [f"{_num(v)}/{total}" if v is not None else "-" for v in vals[2:]]
        else:
            cells = [_num(v) for v in vals]
        if n_bad:
            runs += f", {n_bad} non-finite"
            cells[0] = f"nan ({n_bad}/{summary['runs']})"
        rows.append((label, *cells, runs))
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for j, r in enumerate(rows):
        lines.append(
            f"{r[0]:<{w[0]}}  " + "  ".join(f"{c:>{w[i + 1]}}" for i, c in enumerate(r[1:]))
        )
        if j == 0:
            lines.append("-" * len(lines[0]))
    head = (
        f"scenario {scenario.name!r}: {scenario.n_agents} agent(s), {total} targets, "
        f"plant {scenario.plant}, RTA {'on' if scenario.rta else 'off'}, "
        f"{summary['runs']} run(s)"
    )
    return "\n".join([head, *lines])


def cmd_scenario(args) -> int:
    check_file_target(args.json, args.overwrite)
    check_file_target(args.figure, args.overwrite, "--figure")
    from jaxsat.experiment import (
        make_filter,
        make_plant,
        run_scenario,
        run_scenario_drawn,
        summarize,
        with_rta_setting,
    )
    from jaxsat.scenarios import load_scenario

    sc = with_rta_setting(load_scenario(args.file), args.rta)  # bad files fail here
    from jaxsat.report.figures import plot_run
    from jaxsat.training.checkpoints import load_policy

    policy = load_policy(args.policy)
    from jaxsat.bounds import check_scenario_job

    figure_runs = min(args.runs, args.figure_runs) if (not args.no_figures or args.figure) else 0
    check_scenario_job(
        sc, make_plant(sc), args.runs, figure_runs, max_memory(args), f"scenario {sc.name!r}"
    )
    out, root = _folder(args, f"scenario-{sc.name}")
    write_manifest(
        out,
        make_manifest(
            command=_argv_line(args),
            argv=args._argv,
            policy=(args.policy, policy),
            seeds={"monte_carlo": args.seed},
            plants={sc.plant: repr(_scenario_plant(sc))},
            extra={
                "scenario_file": str(Path(args.file).resolve()),
                "scenario": sc.to_dict(),
                "runs": args.runs,
                "task": "waypoint",
                "rta": args.rta,
            },
        ),
    )
    if root is not None:
        update_latest(root, out)
    _State.set(kept=f"manifest in {out}", resume=_rerun_hint(args))
    t0 = time.perf_counter()
    plant = make_plant(sc)
    rta = make_filter(sc, args.rta, plant)
    drawn = not args.no_figures or args.figure
    if drawn:
        raw, fig = run_scenario_drawn(
            sc,
            policy,
            runs=args.runs,
            figure_runs=args.figure_runs,
            seed=args.seed,
            plant=plant,
            rta=rta,
        )
    else:
        raw = run_scenario(sc, policy, runs=args.runs, seed=args.seed, plant=plant, rta=rta)
    res = summarize(raw)
    el = time.perf_counter() - t0
    table = format_scenario_table(res, sc)
    print(table)
    print(f"({args.runs} runs in {el:.1f} s)")
    (out / "tables.txt").write_text(table + "\n")
    _write_json(out / "results.json", res)
    _write_results_csv(out / "results.csv", {sc.name: {sc.plant: res}}, ("scenario", "plant"))
    written = ["results.json", "results.csv", "tables.txt", "manifest.json"]
    figs = []
    if drawn:
        targets = [args.figure] if args.figure else [out / "figures" / f"{sc.name}.png"]
        for t in targets:
            figs.append(
                plot_run(
                    fig,
                    sc,
                    t,
                    title=f"{sc.name} ({sc.plant} plant)",
                    rta=rta if rta is not None else make_filter(sc, plant=plant),
                    table=raw,
                    rta_label=args.rta or sc.rta_settings()[0],
                )
            )
    if args.json:
        _write_json(args.json, res)
    print(  # paths relative to the working directory when under it, else absolute
        f"wrote {shown(out)}/: {', '.join(written)}"
        + "".join(f", {shown_in(f, out)}" for f in figs)
        + (f", and {shown(args.json)}" if args.json else "")
        + (f"; {shown(root / 'latest')} points at it" if root is not None else "")
    )
    return _nonfinite_exit({sc.name: res})


def _scenario_plant(sc):
    from jaxsat.experiment import make_plant

    try:
        return make_plant(sc)
    except Exception as e:  # pragma: no cover
        return f"unavailable: {e}"


def cmd_sweep(args) -> int:
    """The sweep's own CLI (it reports an interrupt itself: finished chunks are kept)."""
    with doing("loading the sweep engine"):
        from jaxsat.cli.sweep import main as sweep_main

    return sweep_main(args)


def add_ray_options(p) -> None:
    """--ray [ADDRESS] and --ray-workers N (chunks as Ray tasks; docs/sweeps.md)."""
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="compute chunks as Ray tasks: no ADDRESS starts a local Ray runtime on this "
        "machine's cores; 'auto' or HOST:PORT joins a running cluster (needs the ray extra)",
    )
    p.add_argument(
        "--ray-workers",
        type=_positive_int("--ray-workers"),
        default=None,
        metavar="N",
        help="Ray worker processes (default: the cluster's CPUs)",
    )


def cmd_rare(args) -> int:
    with doing("loading the rare-event engine"):
        from jaxsat.cli.rare import main as rare_main

    return rare_main(args)


def add_rta_option(p) -> None:
    """--rta off|pure|default|robust|<zoo name>: no filter, the filter preset where the RTA is
    on, or an RTA zoo filter there."""
    p.add_argument(
        "--rta",
        type=rta_value,
        default=None,
        metavar="{" + ",".join(RTA_SETTINGS) + ",<zoo filter>}",
        help="off (no filter), or the RTA filter where the RTA is on: pure (the "
        "paper's), default, robust (latency-aware, recoverable set, model-error margins; "
        "docs/rta.md) or an RTA zoo filter name (docs/rta.md, e.g. "
        "docking3d-explicit-optimization); default: a scenario file's [rta_params] preset, "
        "else default",
    )
