#!/usr/bin/env python
"""Evaluate the shipped (or a given) low-level policy on the paper's experiments.

    python evaluate.py                       # Exp 1-3 on the cw, sim and cps plants + baseline
    python evaluate.py --runs 32 --json out.json
    python evaluate.py baseline --trials 10000 --json baseline.json
    python evaluate.py scenario my_scenario.toml --runs 64
    python evaluate.py sweep sweep.toml      # Monte Carlo factor sweep (see docs/sweeps.md)
    python evaluate.py rare rare.toml --json p.json   # rare-event probability (docs/rare.md)

Writes results/ (JSON, CSV, tables.txt, figures/*.png) and prints the paper's tables with our
numbers beside the paper's and the difference in percent.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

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


def baseline_metrics(res: dict) -> dict:
    """The Exp-1 'Training baseline' column as experiment metrics (per metre x 2300 m)."""
    col = res["column"]
    return {
        "targets_reached": 4 * res["success_rate"],
        "targets_reached_sd": None,
        "time_s": col["time_s"],
        "time_s_sd": None,
        "distance_m": col["distance_m"],
        "distance_m_sd": None,
        "delta_v": col["delta_v"],
        "delta_v_sd": None,
        "min_separation_m": None,
        "min_separation_m_sd": None,
        "min_chief_distance_m": None,
        "min_chief_distance_m_sd": None,
        "max_speed": res["peak_speed_mean"],
        "max_speed_sd": res["peak_speed_sd"],
        "rta_active_fraction": 0.0,
        "rta_active_fraction_sd": 0.0,
        "runs": res["trials"],
    }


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


def cmd_run(args) -> int:
    import jaxsat
    from jaxsat.baseline import run_baseline
    from jaxsat.experiment import make_filter, make_plant, run_scenario, summarize
    from jaxsat.report.figures import plot_run
    from jaxsat.report.tables import format_experiment_table
    from jaxsat.scenarios import experiment

    policy = jaxsat.load_policy(args.policy)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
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
                sc, policy, runs=1, seed=args.seed, plant=plant, rta=rta, trajectory=True
            )
            plot_run(
                fig,
                sc,
                out / "figures" / f"{e}_{p}.png",
                title=f"{e.upper()} on the {p.upper()} plant "
                f"({'RTA on' if sc.rta else 'RTA off'}), run 0",
            )
        m = results[e][p]
        progress(
            f"{e} {p}: {runs} run(s) in {time.perf_counter() - t0:.1f} s: targets "
            f"{m['targets_reached']:.2f}/{sc.total_targets}, time {m['time_s']:.1f} s"
        )
    tables = "\n\n".join(format_experiment_table(e, results[e]) for e in args.experiments)
    checks = interaction_check(per_agent)
    if checks:
        tables += "\n\n" + checks
    print("\n" + tables)
    (out / "tables.txt").write_text(tables + "\n")
    _write_json(out / "results.json", results)
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        names = sorted({k for e in results.values() for m in e.values() for k in m})
        w.writerow(["experiment", "plant", *names])
        for e, cols in results.items():
            for p, m in cols.items():
                w.writerow([e, p, *[m.get(n) for n in names]])
    if args.json:
        _write_json(args.json, results)
    print(
        f"\nwrote {out}/results.json, results.csv, tables.txt"
        + ("" if args.no_figures else ", figures/*.png")
        + f" in {time.perf_counter() - t_start:.0f} s"
    )
    return 0


def cmd_baseline(args) -> int:
    import jaxsat
    from jaxsat.baseline import exp1_legs, format_baseline, run_baseline

    policy = jaxsat.load_policy(args.policy)
    t0 = time.perf_counter()
    res = run_baseline(policy, trials=args.trials, seed=args.seed)
    legs = exp1_legs(policy)
    res["exp1_legs"] = legs
    print(format_baseline(res))
    print(f"({args.trials} episodes in {time.perf_counter() - t0:.1f} s)")
    if args.json:
        _write_json(args.json, res)
        print(f"wrote {args.json}")
    return 0


def cmd_scenario(args) -> int:
    import jaxsat
    from jaxsat.experiment import make_filter, make_plant, run_scenario, summarize
    from jaxsat.report.figures import plot_run
    from jaxsat.scenarios import load_scenario

    sc = load_scenario(args.file)
    policy = jaxsat.load_policy(args.policy)
    plant = make_plant(sc)
    rta = make_filter(sc, args.rta, plant)
    t0 = time.perf_counter()
    res = summarize(run_scenario(sc, policy, runs=args.runs, seed=args.seed, plant=plant, rta=rta))
    for k_, v in res.items():
        print(f"{k_:>28}: {v}")
    print(f"({args.runs} runs in {time.perf_counter() - t0:.1f} s)")
    if args.figure:
        fig = run_scenario(
            sc, policy, runs=1, seed=args.seed, plant=plant, rta=rta, trajectory=True
        )
        print("wrote", plot_run(fig, sc, args.figure, title=f"{sc.name} ({sc.plant})"))
    if args.json:
        _write_json(args.json, res)
    return 0


def cmd_sweep(args) -> int:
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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="evaluate.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command")

    def rta_flag(p):
        p.add_argument(
            "--rta",
            choices=RTA_PRESETS,
            default="default",
            help="RTA filter preset where the RTA is on: pure (the paper's), default, robust "
            "(latency-aware, recoverable set, margins; docs/rta.md)",
        )

    def common(p):
        p.add_argument("--policy", default=None, help="policy directory (default: the shipped one)")
        p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
        p.add_argument("--json", default=None, metavar="PATH", help="also write the results here")

    r = sub.add_parser("run", help="Exp 1-3 on every plant (the default command)")
    common(r)
    r.add_argument(
        "--runs",
        type=_positive_int("--runs"),
        default=8,
        help="Monte Carlo runs per stochastic plant (sim, cps); default 8",
    )
    r.add_argument("--baseline-trials", type=_positive_int("--baseline-trials"), default=1000)
    r.add_argument(
        "--experiments", nargs="+", choices=EXPERIMENT_NAMES, default=list(EXPERIMENT_NAMES)
    )
    r.add_argument("--plants", nargs="+", choices=PLANT_NAMES, default=list(PLANT_NAMES))
    r.add_argument("--out", default="results", help="output directory (default results/)")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rta_flag(r)
    r.set_defaults(fn=cmd_run)

    b = sub.add_parser("baseline", help="training baseline: fresh random training episodes")
    common(b)
    b.add_argument("--trials", type=_positive_int("--trials"), default=50)
    b.set_defaults(fn=cmd_baseline)

    s = sub.add_parser("scenario", help="a user scenario file (.json/.toml/.yaml)")
    common(s)
    s.add_argument("file")
    s.add_argument("--runs", type=_positive_int("--runs"), default=8)
    s.add_argument("--figure", default=None, metavar="PNG")
    rta_flag(s)
    s.set_defaults(fn=cmd_scenario)

    w = sub.add_parser("sweep", help="Monte Carlo factor sweep from a TOML/YAML/JSON design")
    w.add_argument("config")
    w.add_argument(
        "--out", default=None, help="results table (default results/sweep_<name>.parquet)"
    )
    w.add_argument("--policy", default=None, help="policy directory (default: the shipped one)")
    w.add_argument(
        "--chunk",
        type=_positive_int("--chunk"),
        default=None,
        help="target runs per chunk, the unit of progress and of writing (default 2048)",
    )
    add_ray_options(w)
    rta_flag(w)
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


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
        argv.insert(0, "run")
    args = build_parser().parse_args(argv)
    configure_jax()
    try:
        return args.fn(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"evaluate.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
