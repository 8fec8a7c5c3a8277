"""evaluate.py --policy A B ...: several policies side by side in one table.

``run`` runs every experiment and plant for each policy with the same seeds and prints one
table per experiment (columns: plant x policy, and each policy's CPS/SIM increases);
``baseline`` prints the training-baseline rows of each policy side by side. Both write
``--json`` (run: also its output folder: results.json, tables.txt, manifest.json; no figures).
"""

from __future__ import annotations

import time
from pathlib import Path

from jaxsat.cli.common import (
    _argv_line,
    _folder,
    _nonfinite_exit,
    _write_json,
    _write_results_csv,
    baseline_metrics,
)
from jaxsat.cli.output import check_file_target, make_manifest, update_latest, write_manifest

__all__ = ["multi_policy", "cmd_compare", "policy_label", "format_baseline_compare"]

#: Baseline rows: key of run_baseline's result, label, format.
_BASELINE_ROWS = (
    ("success_rate", "success", "{:.2%}"),
    ("time_s_mean", "time s, mean", "{:.2f}"),
    ("distance_m_mean", "distance m, mean", "{:.2f}"),
    ("straight_m_mean", "straight line m", "{:.2f}"),
    ("path_ratio", "path ratio", "{:.3f}"),
    ("delta_v_mean", "delta-v m/s, mean", "{:.2f}"),
    ("peak_speed_mean", "peak speed m/s", "{:.2f}"),
    ("time_per_m", "time per metre s/m", "{:.3f}"),
    ("delta_v_per_m", "delta-v per metre", "{:.4f}"),
)


def multi_policy(args) -> bool:
    """Normalise ``--policy`` (nargs +): args.policies the list, args.policy the single one
    (None when several); True when several policies were given."""
    given = getattr(args, "policy", None)
    if not isinstance(given, list):
        args.policies = [given]
        return False
    args.policies = given
    args.policy = given[0] if len(given) == 1 else None
    return len(given) > 1


def policy_label(path) -> str:
    """A short column name for a policy argument: its folder's name (a run's export folder
    ``<run>/policy``: the run's name)."""
    p = Path(str(path).rstrip("/"))
    if p.name == "policy" and p.parent.name:
        return p.parent.name
    return p.name or str(path)


def _labels(policies) -> list[str]:
    labels = [policy_label(p) for p in policies]
    if len(set(labels)) != len(labels):
        return [str(p) for p in policies]
    return labels


def format_baseline_compare(results: dict[str, dict]) -> str:
    """Baseline results per policy label -> one table, policies as columns."""
    names = list(results)
    w = max(12, *(len(n) for n in names))
    lines = [f"{'training baseline':<22}" + "".join(f" | {n:>{w}}" for n in names)]
    lines.append("-" * len(lines[0]))
    for key, label, fmt in _BASELINE_ROWS:
        cells = [results[n].get(key) for n in names]
        text = ["-" if v is None else fmt.format(v) for v in cells]
        lines.append(f"{label:<22}" + "".join(f" | {t:>{w}}" for t in text))
    lines.append(f"(trials per policy: {results[names[0]]['trials']}, the same episodes)")
    return "\n".join(lines)


def _compare_baseline(args) -> int:
    from jaxsat.baseline import run_baseline
    from jaxsat.training.checkpoints import load_policy

    check_file_target(args.json, args.overwrite)
    out = {}
    loaded = [load_policy(p) for p in args.policies]  # every one before any compute
    for label, path, policy in zip(_labels(args.policies), args.policies, loaded, strict=True):
        t0 = time.perf_counter()
        out[label] = run_baseline(policy, trials=args.trials, seed=args.seed)
        out[label]["policy"] = str(path)
        out[label]["policy_digest"] = policy.digest
        print(f"{label}: {args.trials} episodes in {time.perf_counter() - t0:.1f} s", flush=True)
    print(format_baseline_compare(out))
    if args.json:
        _write_json(args.json, out)
        print(f"wrote {args.json}")
    return 0


def _compare_run(args) -> int:
    from jaxsat.baseline import run_baseline
    from jaxsat.experiment import make_filter, make_plant, run_scenario, summarize, with_rta_setting
    from jaxsat.report.tables import format_compare_table
    from jaxsat.scenarios import experiment
    from jaxsat.training.checkpoints import load_policy

    check_file_target(args.json, args.overwrite)
    labels = _labels(args.policies)
    loaded = [load_policy(p) for p in args.policies]  # every one before any output
    out, root = _folder(args, "compare")
    manifest = make_manifest(
        command=_argv_line(args),
        argv=args._argv,
        policy=list(zip(args.policies, loaded, strict=True)),
        seeds={"monte_carlo": args.seed, "baseline": args.seed},
        plants={p: p for p in args.plants},
        extra={"experiments": list(args.experiments), "runs": args.runs, "compare": labels},
    )
    write_manifest(out, manifest)
    if root is not None:
        update_latest(root, out)
    results: dict = {e: {n: {} for n in labels} for e in args.experiments}
    t_start = time.perf_counter()
    for label, policy in zip(labels, loaded, strict=True):
        if "exp1" in args.experiments:
            base = run_baseline(policy, trials=args.baseline_trials, seed=args.seed)
            results["exp1"][label]["baseline"] = baseline_metrics(base)
        for e in args.experiments:
            for p in args.plants:
                sc = with_rta_setting(experiment(e, p), args.rta)
                runs = 1 if p == "cw" else args.runs
                plant = make_plant(sc)
                rta = make_filter(sc, args.rta, plant)
                res = run_scenario(sc, policy, runs=runs, seed=args.seed, plant=plant, rta=rta)
                results[e][label][p] = summarize(res)
                el = time.perf_counter() - t_start
                print(f"{label} {e} {p}: {runs} run(s) (elapsed {el:.0f} s)", flush=True)
    cols = (["baseline"] if "exp1" in args.experiments else []) + list(args.plants)
    tables = "\n\n".join(
        format_compare_table(e, results[e], [c for c in cols if c != "baseline" or e == "exp1"])
        for e in args.experiments
    )
    print("\n" + tables)
    (out / "tables.txt").write_text(tables + "\n")
    doc = {"policies": dict(zip(labels, map(str, args.policies), strict=True)), **results}
    _write_json(out / "results.json", doc)
    _write_results_csv(out / "results.csv", results, ("experiment", "policy", "plant"))
    if args.json:
        _write_json(args.json, doc)
    print(f"\nwrote {out}/ in {time.perf_counter() - t_start:.0f} s")
    flat = {f"{e}/{n}": results[e][n] for e in results for n in results[e]}
    return _nonfinite_exit(flat)


def cmd_compare(args) -> int:
    """Several --policy values: run and baseline compare them; other commands refuse."""
    if args.command == "baseline":
        return _compare_baseline(args)
    if args.command in (None, "run"):
        return _compare_run(args)
    raise ValueError(f"--policy takes one policy for {args.command} (several: run, baseline)")
