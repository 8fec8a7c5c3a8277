#!/usr/bin/env python
"""Evaluate the shipped (or a given) low-level policy on the paper's experiments.

    evaluate.py                              # = evaluate.py run: Exp 1-3 x {cw, sim, cps}
    evaluate.py --runs 32 --json out.json    # run's options work without the word "run"
    evaluate.py --policy runs/<run>/policy   # a policy you trained (train.py --export DIR)
    evaluate.py baseline --trials 10000 --json baseline.json
    evaluate.py scenario my_scenario.toml --runs 64   # docs/scenarios.md: the file format
    evaluate.py sweep sweep.toml             # Monte Carlo factor sweep (docs/sweeps.md)
    evaluate.py rare rare.toml --json p.json # rare-event probability (docs/rare.md)

run and scenario write a new folder results/<timestamp>-<what>/ (results.json, results.csv,
tables.txt, manifest.json, figures) and point results/latest at it; --out DIR writes there
instead and refuses a folder that already holds results unless --overwrite.
Exit status: 0 ok; 2 bad input; 3 a metric was non-finite in some run; 130 interrupted.
Installed as jaxsat-evaluate; evaluate.py in a checkout is the same program.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

from jaxsat.cli.output import (
    check_file_target,
    make_manifest,
    new_run_folder,
    prepare_out,
    update_latest,
    write_manifest,
)
from jaxsat.plants.registry import PLANT_NAMES  # the one registry of plant presets
from jaxsat.rta.barriers import RTA_PRESETS

EXPERIMENT_NAMES = ("exp1", "exp2", "exp3")


def _positive_int(name):
    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {s!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {v}")
        return v

    return parse


def _jsonable(x):
    """Replace non-finite floats by None (strict JSON) recursively."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(data), indent=2, allow_nan=False))
    return path


#: Interrupt handling: what a command has kept so far and how to go on (one line on Ctrl-C).
_PROGRESS = {"kept": "nothing written yet", "resume": "rerun the same command"}


class _State:
    """What ``main`` says when interrupted."""

    @staticmethod
    def set(kept=None, resume=None):
        if kept is not None:
            _PROGRESS["kept"] = kept
        if resume is not None:
            _PROGRESS["resume"] = resume


def baseline_metrics(res: dict) -> dict:
    """The Exp-1 'Training baseline' column as experiment metrics (per metre x 2300 m).

    Derived figures (ratios of means over the episodes), so no per-run min/max: those are
    None; ``max_speed_max`` is the largest peak speed over the episodes."""
    col = res["column"]
    n = int(res["trials"])

    def metric(name, value, sd=None, vmax=None):
        bad = value is not None and not math.isfinite(value)
        return {
            name: value,
            f"{name}_sd": sd,
            f"{name}_min": None,
            f"{name}_max": vmax,
            f"{name}_nonfinite": n if bad else 0,
            f"{name}_runs": 0 if (bad or value is None) else n,
        }

    out: dict = {}
    out |= metric("targets_reached", 4 * res["success_rate"])
    out |= metric("time_s", col["time_s"])
    out |= metric("distance_m", col["distance_m"])
    out |= metric("delta_v", col["delta_v"])
    out |= metric("min_separation_m", None)
    out |= metric("min_chief_distance_m", None)
    out |= metric("max_speed", res["peak_speed_mean"], res["peak_speed_sd"], res["peak_speed_max"])
    out |= metric("rta_active_fraction", 0.0, 0.0)
    out["runs"] = n
    # random training episodes: no second agent and no chief
    out["not_applicable"] = ["min_chief_distance_m", "min_separation_m"]
    return out


def interaction_check(per_agent: dict) -> str:
    """Exp 2 agent 1 against Exp 1 (same start and legs, no RTA): no interaction expected."""
    import numpy as np

    lines = []
    for p in PLANT_NAMES:
        if ("exp1", p) not in per_agent or ("exp2", p) not in per_agent:
            continue
        one, two = per_agent[("exp1", p)], per_agent[("exp2", p)]
        row = [f"{p:>4}"]
        for key, label in (
            ("time_s", "time s"),
            ("distance_m", "distance m"),
            ("delta_v", "dv m/s"),
        ):
            a = np.asarray(one[f"per_agent_{key}"])[:, 0]
            b = np.asarray(two[f"per_agent_{key}"])[:, 0]
            row.append(f"{label} {b.mean():8.1f} vs {a.mean():8.1f} +- {a.std():.1f}")
        lines.append("  ".join(row))
    if not lines:
        return ""
    head = "== EXP2 agent 1 vs EXP1 (same legs, RTA off: the agents do not interact) =="
    return "\n".join([head, *lines])


def _argv_line(args) -> str:
    import shlex

    return shlex.join(["evaluate.py", *args._argv])


def _rerun_hint(args) -> str:
    """How to start again: the same command (a new folder), or with --overwrite for --out."""
    line = _argv_line(args)
    if args.out is not None and not args.overwrite:
        return f"start again with: {line} --overwrite"
    return f"start again with: {line}"


def _folder(args, what: str) -> tuple[Path, Path | None]:
    """The output folder of run/scenario (checked before anything compiles) and its root."""
    if args.out is not None:
        return prepare_out(args.out, args.overwrite), None
    root = Path(args.results_root)
    return new_run_folder(root, what), root


def _plant_presets(plants) -> dict:
    from jaxsat.experiment import make_plant
    from jaxsat.scenarios import experiment

    out = {}
    for p in plants:
        try:
            out[p] = repr(make_plant(experiment("exp2", p)))
        except Exception as e:  # pragma: no cover - recorded, never fatal
            out[p] = f"unavailable: {e}"
    return out


def _write_results_csv(path: Path, results: dict) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        names = sorted({k for e in results.values() for m in e.values() for k in m})
        w.writerow(["experiment", "plant", *names])
        for e, cols in results.items():
            for p, m in cols.items():
                row = []
                for n in names:
                    v = m.get(n)
                    row.append(";".join(map(str, v)) if isinstance(v, (list, tuple)) else v)
                w.writerow([e, p, *row])


def _nonfinite_exit(results: dict) -> int:
    """Exit status 3 with one stderr line naming every non-finite metric, else 0."""
    from jaxsat.metrics import nonfinite_report

    bad = nonfinite_report(results)
    if not bad:
        return 0
    print("evaluate.py: non-finite results: " + "; ".join(bad), file=sys.stderr)
    return 3


def cmd_run(args) -> int:
    check_file_target(args.json, args.overwrite)
    import jaxsat
    from jaxsat.baseline import run_baseline
    from jaxsat.experiment import make_filter, make_plant, run_scenario, summarize
    from jaxsat.report.figures import plot_run
    from jaxsat.report.tables import format_experiment_table
    from jaxsat.scenarios import experiment

    policy = jaxsat.load_policy(args.policy)
    what = "run"
    if list(args.experiments) != list(EXPERIMENT_NAMES) or list(args.plants) != list(PLANT_NAMES):
        what = "run-" + "-".join([*args.experiments, *args.plants])
    out, root = _folder(args, what)
    manifest = make_manifest(
        command=_argv_line(args),
        argv=args._argv,
        policy=args.policy,
        seeds={"monte_carlo": args.seed, "baseline": args.seed},
        plants=_plant_presets(args.plants),
        extra={
            "experiments": list(args.experiments),
            "runs": args.runs,
            "baseline_trials": args.baseline_trials,
            "figures": not args.no_figures,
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
    for e, p in jobs:
        k += 1
        sc = experiment(e, p)
        runs = 1 if p == "cw" else args.runs  # the CW plant is deterministic
        t0 = time.perf_counter()
        plant = make_plant(sc)
        rta = make_filter(sc, args.rta, plant)
        res = run_scenario(sc, policy, runs=runs, seed=args.seed, plant=plant, rta=rta)
        results[e][p] = summarize(res)
        per_agent[(e, p)] = res
        if not args.no_figures:
            fig = run_scenario(
                sc,
                policy,
                runs=min(runs, args.figure_runs),
                seed=args.seed,
                plant=plant,
                rta=rta,
                trajectory=True,
            )
            plot_run(
                fig,
                sc,
                out / "figures" / f"{e}_{p}.png",
                title=f"{e.upper()} on the {p.upper()} plant ({'RTA on' if sc.rta else 'RTA off'})",
                rta=rta if rta is not None else make_filter(sc),
            )
        m = results[e][p]
        progress(
            f"{e} {p}: {runs} run(s) in {time.perf_counter() - t0:.1f} s: targets "
            f"{_num(m['targets_reached'])}/{sc.total_targets}, time {_num(m['time_s'])} s"
        )
        _State.set(
            kept=f"{k}/{total} jobs done, nothing but the manifest"
            + ("" if args.no_figures else " and figures")
            + f" written to {out} (results are written at the end)"
        )
    tables = "\n\n".join(format_experiment_table(e, results[e]) for e in args.experiments)
    checks = interaction_check(per_agent)
    if checks:
        tables += "\n\n" + checks
    print("\n" + tables)
    (out / "tables.txt").write_text(tables + "\n")
    _write_json(out / "results.json", results)
    _write_results_csv(out / "results.csv", results)
    if args.json:
        _write_json(args.json, results)
    print(
        f"\nwrote {out}/: results.json, results.csv, tables.txt, manifest.json"
        + ("" if args.no_figures else ", figures/*.png")
        + (f" (and {args.json})" if args.json else "")
        + (f"; {root / 'latest'} points at it" if root is not None else "")
        + f" in {time.perf_counter() - t_start:.0f} s"
    )
    return _nonfinite_exit(results)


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
    import jaxsat
    from jaxsat.baseline import exp1_legs, format_baseline, run_baseline

    policy = jaxsat.load_policy(args.policy)
    t0 = time.perf_counter()
    res = run_baseline(policy, trials=args.trials, seed=args.seed)
    legs = exp1_legs(policy)
    res["exp1_legs"] = legs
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
    from jaxsat.scenarios import load_scenario

    sc = load_scenario(args.file)  # bad files fail here, before anything compiles
    import jaxsat
    from jaxsat.experiment import make_filter, make_plant, run_scenario, summarize
    from jaxsat.report.figures import plot_run

    policy = jaxsat.load_policy(args.policy)
    out, root = _folder(args, f"scenario-{sc.name}")
    write_manifest(
        out,
        make_manifest(
            command=_argv_line(args),
            argv=args._argv,
            policy=args.policy,
            seeds={"monte_carlo": args.seed},
            plants={sc.plant: repr(_scenario_plant(sc))},
            extra={
                "scenario_file": str(Path(args.file).resolve()),
                "scenario": sc.to_dict(),
                "runs": args.runs,
            },
        ),
    )
    if root is not None:
        update_latest(root, out)
    _State.set(kept=f"manifest in {out}", resume=_rerun_hint(args))
    t0 = time.perf_counter()
    plant = make_plant(sc)
    rta = make_filter(sc, args.rta, plant)
    res = summarize(run_scenario(sc, policy, runs=args.runs, seed=args.seed, plant=plant, rta=rta))
    el = time.perf_counter() - t0
    table = format_scenario_table(res, sc)
    print(table)
    print(f"({args.runs} runs in {el:.1f} s)")
    (out / "tables.txt").write_text(table + "\n")
    _write_json(out / "results.json", res)
    written = ["results.json", "tables.txt", "manifest.json"]
    figs = []
    if not args.no_figures or args.figure:
        fig = run_scenario(
            sc,
            policy,
            runs=min(args.runs, args.figure_runs),
            seed=args.seed,
            plant=plant,
            rta=rta,
            trajectory=True,
        )
        targets = [args.figure] if args.figure else [out / "figures" / f"{sc.name}.png"]
        for t in targets:
            figs.append(
                plot_run(
                    fig,
                    sc,
                    t,
                    title=f"{sc.name} ({sc.plant} plant)",
                    rta=rta if rta is not None else make_filter(sc),
                )
            )
    if args.json:
        _write_json(args.json, res)
    print(
        f"wrote {out}/: {', '.join(written)}"
        + "".join(f", {f}" for f in figs)
        + (f", and {args.json}" if args.json else "")
        + (f"; {root / 'latest'} points at it" if root is not None else "")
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
    from jaxsat.sweep import main as sweep_main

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
    from jaxsat.rare.cli import main as rare_main

    return rare_main(args)


def add_rta_option(p) -> None:
    """--rta pure|default|robust: the filter preset where the RTA is on."""
    p.add_argument(
        "--rta",
        choices=RTA_PRESETS,
        default=None,
        help="RTA filter preset where the RTA is on: pure (the paper's), default, robust "
        "(latency-aware, recoverable set, model-error margins; docs/rta.md); default: a "
        "scenario file's [rta_params] preset, else default",
    )


class _Parser(argparse.ArgumentParser):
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
        p.add_argument(
            "--policy",
            default=None,
            help="exported policy folder, training run folder or a shipped policy's name "
            "(default: the shipped ll_ppo)",
        )
        p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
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
    w.set_defaults(fn=cmd_sweep)

    q = sub.add_parser(
        "rare", help="rare-event probability (mc, ce) or worst case (search) from a config"
    )
    q.add_argument("config", help="rare-event config (.toml/.yaml/.json; docs/rare.md)")
    q.add_argument("--json", default=None, metavar="OUT", help="write the result here")
    q.add_argument("--figure", default=None, metavar="PNG", help="draw the result here")
    q.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="results directory, resumable (default results/rare_<name>; '-': keep in memory)",
    )
    q.add_argument("--policy", default=None, help="policy directory (default: the shipped one)")
    add_ray_options(q)
    q.set_defaults(fn=cmd_rare)
    return ap


def configure_jax() -> None:
    """Process setup, before any compute: float64 for the SIM plant's ECI propagation and the
    RTA quadratic program (JAX's 64-bit mode; the policy stays float32), quiet brax import."""
    import jax

    from jaxsat._compat import quiet_brax_import

    jax.config.update("jax_enable_x64", True)
    quiet_brax_import()


def _interrupted_line() -> str:
    return f"evaluate.py: interrupted; kept: {_PROGRESS['kept']}; {_PROGRESS['resume']}"


def _exit_on_sigint(signum, frame):  # pragma: no cover - exercised through a real SIGINT
    """Ctrl-C in run/scenario/baseline: one line, exit 130 at once. A KeyboardInterrupt can be
    swallowed (raised inside a gc callback it is only printed as 'Exception ignored'), so
    these commands leave by os._exit; everything they keep is already on disk."""
    try:
        sys.stdout.flush()
    except Exception:
        pass
    print(_interrupted_line(), file=sys.stderr, flush=True)
    os._exit(130)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    previous = None
    try:
        if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
            argv.insert(0, "run")
        args = build_parser().parse_args(argv)
        args._argv = argv
        if getattr(args, "fn", None) is None:
            build_parser().print_help()
            return 0
        _State.set(kept="nothing written yet", resume="rerun the same command")
        if threading.current_thread() is threading.main_thread():
            # sweep: Python's KeyboardInterrupt (its CLI keeps finished chunks and says so)
            handler = signal.default_int_handler if args.fn is cmd_sweep else _exit_on_sigint
            previous = signal.signal(signal.SIGINT, handler)
        configure_jax()
        return args.fn(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"evaluate.py: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted_line(), file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    sys.exit(main())
