#!/usr/bin/env python
"""Evaluate the shipped (or a given) low-level policy on the paper's experiments.

    evaluate.py                              # = evaluate.py run: Exp 1-3 x {cw, sim, cps}
    evaluate.py --runs 32 --json out.json    # run's options work without the word "run"
    evaluate.py --policy runs/<run>/policy   # a policy you trained (train.py --export DIR)
    evaluate.py --policy ll_ppo ll_ppo_rta   # several policies side by side (run, baseline)
    evaluate.py baseline --trials 10000 --json baseline.json
    evaluate.py scenario my_scenario.toml --runs 64   # docs/scenarios.md: the file format
    evaluate.py sweep sweep.toml             # Monte Carlo factor sweep (docs/sweeps.md)
    evaluate.py rare rare.toml --json p.json # rare-event probability (docs/rare.md)
    evaluate.py inspection --runs 64         # HL inspection planners (docs/inspection.md)
    evaluate.py task docking --policy P --rta docking3d-explicit-optimization --json d.json

run and scenario write a new folder results/<timestamp>-<what>/ (results.json, results.csv,
tables.txt, manifest.json, figures) and point results/latest at it; --out DIR writes there
instead and refuses a folder that already holds results unless --overwrite.
Exit status: 0 ok; 2 bad input; 3 a metric was non-finite in some run; 130 interrupted.
Installed as jaxsat-evaluate; evaluate.py in a checkout is the same program.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from jaxsat.cli.commands import (
    _num,
    add_ray_options,
    add_rta_option,
    cmd_baseline,
    cmd_rare,
    cmd_scenario,
    cmd_sweep,
)
from jaxsat.cli.common import (
    EXPERIMENT_NAMES,
    _argv_line,
    _exit_on_sigint,
    _folder,
    _interrupted_line,
    _one_line,
    _plant_presets,
    _positive_int,
    _rerun_hint,
    _seed,
    _State,
    add_bounds_options,
    baseline_metrics,
    configure_jax,
    interaction_check,
    max_memory,
    no_cache,
    write_run_results,
)
from jaxsat.cli.compare import cmd_compare, multi_policy
from jaxsat.cli.heartbeat import Heartbeat
from jaxsat.cli.inspection import add_inspection_parser
from jaxsat.cli.output import (
    check_file_target,
    make_manifest,
    update_latest,
    write_manifest,
)
from jaxsat.cli.parser import OneLineParser
from jaxsat.cli.task import add_task_parser
from jaxsat.plants.registry import PLANT_NAMES  # the one registry of plant presets


def cmd_run(args) -> int:
    check_file_target(args.json, args.overwrite)
    from jaxsat.baseline import run_baseline
    from jaxsat.bounds import check_scenario_job
    from jaxsat.experiment import (
        make_filter,
        make_plant,
        run_scenario,
        run_scenario_drawn,
        summarize,
        with_rta_setting,
    )
    from jaxsat.report.figures import FigureQueue
    from jaxsat.report.tables import format_experiment_table
    from jaxsat.scenarios import experiment
    from jaxsat.training.checkpoints import load_policy

    policy = load_policy(args.policy)
    for e in args.experiments:  # bounds before any output or compile
        for p in args.plants:
            sc, runs = experiment(e, p), 1 if p == "cw" else args.runs
            fig = 0 if args.no_figures else min(runs, args.figure_runs)
            what = f"{e} on {p} with --runs {args.runs}"
            check_scenario_job(sc, make_plant(sc), runs, fig, max_memory(args), what)
    what = "run"
    if list(args.experiments) != list(EXPERIMENT_NAMES) or list(args.plants) != list(PLANT_NAMES):
        what = "run-" + "-".join([*args.experiments, *args.plants])
    out, root = _folder(args, what)
    manifest = make_manifest(
        command=_argv_line(args),
        argv=args._argv,
        policy=(args.policy, policy),
        seeds={"monte_carlo": args.seed, "baseline": args.seed},
        plants=_plant_presets(args.plants),
        extra={
            "experiments": list(args.experiments),
            "runs": args.runs,
            "baseline_trials": args.baseline_trials,
            "figures": not args.no_figures,
            "task": "waypoint",
            "rta": args.rta,
        },
    )
    write_manifest(out, manifest)
    if root is not None:
        update_latest(root, out)
    _State.set(kept=f"manifest in {out}", resume=_rerun_hint(args))
    jobs = [(e, p) for e in args.experiments for p in args.plants]
    total = len(jobs) + (1 if "exp1" in args.experiments else 0)
    results: dict[str, dict] = {e: {} for e in args.experiments}
    per_agent: dict[tuple[str, str], dict] = {}
    t_start = time.perf_counter()
    k = 0

    def progress(msg):
        el = time.perf_counter() - t_start
        print(f"[{k}/{total}] {msg} (elapsed {el:.0f} s)", flush=True)

    if "exp1" in args.experiments:
        k += 1
        t0 = time.perf_counter()
        base = run_baseline(policy, trials=args.baseline_trials, seed=args.seed)
        results["exp1"]["baseline"] = baseline_metrics(base)
        progress(
            f"training baseline: {args.baseline_trials} random episodes "
            f"in {time.perf_counter() - t0:.1f} s"
        )
    with FigureQueue() as figures:  # each figure drawn while the next job computes
        for e, p in jobs:
            k += 1
            sc = with_rta_setting(experiment(e, p), args.rta)
            runs = 1 if p == "cw" else args.runs  # the CW plant is deterministic
            t0 = time.perf_counter()
            plant = make_plant(sc)
            rta = make_filter(sc, args.rta, plant)
            if args.no_figures:
                res = run_scenario(sc, policy, runs=runs, seed=args.seed, plant=plant, rta=rta)
            else:
                res, fig = run_scenario_drawn(
                    sc,
                    policy,
                    runs=runs,
                    figure_runs=args.figure_runs,
                    seed=args.seed,
                    plant=plant,
                    rta=rta,
                )
            results[e][p] = summarize(res)
            per_agent[(e, p)] = res
            if not args.no_figures:
                figures.submit(
                    fig,
                    sc,
                    out / "figures" / f"{e}_{p}.png",
                    title=f"{e.upper()} on the {p.upper()} plant "
                    f"({'RTA on' if sc.rta else 'RTA off'})",
                    rta=rta if rta is not None else make_filter(sc, plant=plant),
                    table=res,
                    rta_label=args.rta or sc.rta_settings()[0],
                )
            m = results[e][p]
            progress(
                f"{e} {p}: {runs} run(s) in {time.perf_counter() - t0:.1f} s: targets "
                f"{_num(m['targets_reached'])}/{sc.total_targets}, time {_num(m['time_s'])} s"
            )
            _State.set(
                kept=f"{k}/{total} jobs done, nothing but the manifest"
                + ("" if args.no_figures else " and the figures drawn so far")
                + f" written to {out} (results are written at the end)"
            )
    tables = "\n\n".join(format_experiment_table(e, results[e]) for e in args.experiments)
    checks = interaction_check(per_agent)
    if checks:
        tables += "\n\n" + checks
    return write_run_results(out, root, args, results, tables, t_start)


class _Parser(OneLineParser):
    """Top-level parser whose --help also lists the default command's (run's) options."""

    run_parser: argparse.ArgumentParser | None = None

    def format_help(self):
        text = super().format_help()
        if self.run_parser is None:
            return text
        run = self.run_parser.format_help().split("\n\n", 1)
        body = run[1] if len(run) > 1 else run[0]
        return (
            text
            + "\nthe default command, run (evaluate.py [run] [options]):\n"
            + self.run_parser.format_usage()
            + "\n"
            + body
        )


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="evaluate.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", title="commands", metavar="COMMAND")

    def common(p, *, folder=True):
        no_cache(p)
        p.add_argument(
            "--policy",
            nargs="+",
            default=None,
            help="exported policy folder, training run folder or a shipped policy's name "
            "(default: the shipped ll_ppo); run and baseline take several, side by side",
        )
        p.add_argument("--seed", type=_seed, default=0, help="Monte Carlo seed (default 0)")
        add_bounds_options(p)
        p.add_argument(
            "--json", default=None, metavar="PATH", help="also write the results to this file"
        )
        p.add_argument(
            "--overwrite",
            action="store_true",
            help="allow replacing an existing --json file"
            + (" or the results in an existing --out folder" if folder else ""),
        )
        if folder:
            p.add_argument(
                "--out",
                default=None,
                metavar="DIR",
                help="write into DIR (refused if it holds results, unless --overwrite); "
                "default: a new folder RESULTS_ROOT/<timestamp>-<what>/",
            )
            p.add_argument(
                "--results-root",
                default="results",
                metavar="DIR",
                help="parent of the timestamped folders and the 'latest' link (default results)",
            )
            p.add_argument(
                "--figure-runs",
                type=_positive_int("--figure-runs"),
                default=8,
                help="Monte Carlo runs drawn in each figure, run 0 bold (default 8)",
            )

    r = sub.add_parser(
        "run",
        help="Exp 1-3 on every plant + training baseline (the default command)",
        description="Exp 1-3 on the cw, sim and cps plants and the training baseline; prints "
        "the paper's tables with ours beside them.",
    )
    common(r)
    r.add_argument(
        "--runs",
        type=_positive_int("--runs"),
        default=8,
        help="Monte Carlo runs per stochastic plant (sim, cps); default 8 (cw: always 1)",
    )
    r.add_argument(
        "--baseline-trials",
        type=_positive_int("--baseline-trials"),
        default=1000,
        help="random training episodes of the Exp-1 training-baseline column (default 1000)",
    )
    r.add_argument(
        "--experiments",
        nargs="+",
        choices=EXPERIMENT_NAMES,
        default=list(EXPERIMENT_NAMES),
        help="which experiments (default all three)",
    )
    r.add_argument(
        "--plants",
        nargs="+",
        choices=PLANT_NAMES,
        default=list(PLANT_NAMES),
        help="which plants (default all three)",
    )
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_rta_option(r)
    r.set_defaults(fn=cmd_run)
    ap.run_parser = r

    b = sub.add_parser(
        "baseline",
        help="training baseline: fresh random training episodes",
        description="The paper's training baseline: fresh random WaypointEnv episodes.",
    )
    common(b, folder=False)
    b.add_argument(
        "--trials", type=_positive_int("--trials"), default=50, help="episodes (default 50)"
    )
    b.set_defaults(fn=cmd_baseline)

    s = sub.add_parser(
        "scenario",
        help="a user scenario file (.json/.toml/.yaml, docs/scenarios.md)",
        description="Monte Carlo runs of a scenario file (format: docs/scenarios.md).",
    )
    common(s)
    s.add_argument("file", help="scenario file: .json, .toml, .yaml or .yml")
    s.add_argument(
        "--runs", type=_positive_int("--runs"), default=8, help="Monte Carlo runs (default 8)"
    )
    s.add_argument(
        "--figure",
        default=None,
        metavar="PNG",
        help="write the figure to this file instead of the output folder",
    )
    s.add_argument("--no-figures", action="store_true", help="skip the figure")
    add_rta_option(s)
    s.set_defaults(fn=cmd_scenario)

    w = sub.add_parser(
        "sweep",
        help="Monte Carlo factor sweep from a TOML/YAML/JSON design (docs/sweeps.md)",
        description="Resumable Monte Carlo factor sweep (docs/sweeps.md). Interrupt it at any "
        "time; rerunning the same command continues where it stopped.",
    )
    w.add_argument("config", help="sweep design file: .toml, .yaml, .yml or .json")
    w.add_argument(
        "--out", default=None, help="results table (default results/sweep_<name>.parquet)"
    )
    w.add_argument("--policy", default=None, help="policy folder or shipped name (default: ll_ppo)")
    w.add_argument(
        "--chunk",
        type=_positive_int("--chunk"),
        default=None,
        help="target runs per chunk, the unit of progress and of writing (default 2048)",
    )
    add_ray_options(w)
    add_rta_option(w)
    no_cache(w)
    add_bounds_options(w)
    w.set_defaults(fn=cmd_sweep)

    q = sub.add_parser(
        "rare", help="rare-event probability (mc, ce) or worst case (search) from a config"
    )
    q.add_argument("config", help="rare-event config (.toml/.yaml/.json; docs/rare.md)")
    q.add_argument("--json", default=None, metavar="OUT", help="write the result here")
    q.add_argument("--figure", default=None, metavar="PNG", help="draw the result here")
    q.add_argument(
        "--overwrite", action="store_true", help="allow replacing an existing --json or --figure"
    )
    q.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="results directory, resumable (default results/rare_<name>; '-': keep in memory)",
    )
    q.add_argument("--policy", default=None, help="policy directory (default: the shipped one)")
    add_ray_options(q)
    no_cache(q)
    add_bounds_options(q)
    q.set_defaults(fn=cmd_rare)
    add_inspection_parser(sub, common)
    add_task_parser(sub)
    return ap


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    previous = None
    try:
        if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
            argv.insert(0, "run")
        args = build_parser().parse_args(argv)
        args._argv = argv
        if multi_policy(args):  # --policy A B ...: one table, policies side by side
            args.fn = cmd_compare
        if getattr(args, "fn", None) is None:
            build_parser().print_help()
            return 0
        _State.set(kept="nothing written yet", resume="rerun the same command")
        if threading.current_thread() is threading.main_thread():
            # sweep: Python's KeyboardInterrupt (its CLI keeps finished chunks and says so)
            handler = signal.default_int_handler if args.fn is cmd_sweep else _exit_on_sigint
            previous = signal.signal(signal.SIGINT, handler)
        with Heartbeat():  # a status line while an import, a compile or a first call blocks
            configure_jax(args)
            return args.fn(args)
    except (ValueError, OSError) as e:  # bad input; an output that cannot be written
        print(f"evaluate.py: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted_line(), file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    sys.exit(main())
