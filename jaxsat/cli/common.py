"""Helpers shared by the evaluate.py commands: output folders, JSON, progress state."""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

from jaxsat.activity import doing
from jaxsat.cli.interrupt import leave_interrupted
from jaxsat.cli.output import (
    new_run_folder,
    prepare_out,
    shown,
)
from jaxsat.plants.registry import PLANT_NAMES  # the one registry of plant presets
from jaxsat.validation import jsonable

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


def _seed(s):
    """--seed: an integer in [0, 2^32 - 1] (the PRNG seeds' range)."""
    try:
        v = int(s)
    except ValueError:
        v = None
    if v is None or not 0 <= v <= 2**32 - 1:
        raise argparse.ArgumentTypeError(f"--seed must be an integer in [0, 2^32 - 1], got {s!r}")
    return v


def _memory(s):
    """--max-memory: a size (8G, 512M, bytes)."""
    from jaxsat.bounds import parse_memory

    try:
        return parse_memory(s)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_bounds_options(p) -> None:
    """--max-memory SIZE: refuse a job whose estimated working memory exceeds it."""
    p.add_argument(
        "--max-memory",
        type=_memory,
        default=None,
        metavar="SIZE",
        help="refuse, before computing, a job whose estimated working memory exceeds SIZE "
        "(8G, 512M; default: half of this machine's memory)",
    )


def max_memory(args) -> int:
    from jaxsat.bounds import default_max_memory

    v = getattr(args, "max_memory", None)
    return default_max_memory() if v is None else v


def _write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False))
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


def _write_results_csv(path: Path, results: dict, keys=("experiment", "plant")) -> None:
    """One CSV row per leaf of ``results`` nested ``len(keys)`` deep (e.g. experiment ->
    plant -> {metric: value}): the keys' columns, then every metric's (lists joined by ';')."""

    def rows(d, depth, prefix):
        if depth == len(keys):
            yield prefix, d
            return
        for k, v in d.items():
            yield from rows(v, depth + 1, (*prefix, k))

    flat = list(rows(results, 0, ()))
    names = sorted({n for _, m in flat for n in m})
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*keys, *names])
        for prefix, m in flat:
            vals = [m.get(n) for n in names]
            w.writerow(
                [
                    *prefix,
                    *(";".join(map(str, v)) if isinstance(v, (list, tuple)) else v for v in vals),
                ]
            )


def _nonfinite_exit(results: dict) -> int:
    """Exit status 3 with one stderr line naming every non-finite metric, else 0."""
    from jaxsat.metrics import nonfinite_report

    bad = nonfinite_report(results)
    if not bad:
        return 0
    print("evaluate.py: non-finite results: " + "; ".join(bad), file=sys.stderr)
    return 3


def _interrupted_line() -> str:
    return f"evaluate.py: interrupted; kept: {_PROGRESS['kept']}; {_PROGRESS['resume']}"


def _exit_on_sigint(signum, frame):  # pragma: no cover - exercised through a real SIGINT
    """Ctrl-C in run/scenario/baseline: one line, exit 130 at once (``leave_interrupted``)."""
    leave_interrupted(_interrupted_line())


def _one_line(e: Exception) -> str:
    """An error as one line; an OS error as 'PATH: reason'."""
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"cannot use {e.filename}: {e.strerror}"
    return " ".join(str(e).split())


def no_cache(p) -> None:
    from jaxsat.compile_cache import add_option  # imports no jax

    add_option(p)


def configure_jax(args=None) -> None:
    """Process setup, before any compute: float64 for the SIM plant's ECI propagation and the
    RTA quadratic program (JAX's 64-bit mode; the policy stays float32), the persistent
    compilation cache (``jaxsat.compile_cache``) unless --no-cache, quiet brax import."""
    import jax

    from jaxsat import compile_cache
    from jaxsat._compat import quiet_brax_import

    jax.config.update("jax_enable_x64", True)
    compile_cache.configure(enabled=not getattr(args, "no_cache", False))
    with doing("importing brax"):  # seconds, more under load
        quiet_brax_import()


def write_run_results(out: Path, root, args, results: dict, tables: str, t_start: float) -> int:
    """The end of run and inspection: print the tables, write tables.txt, results.json,
    results.csv (and --json), say what was written; the exit status (``_nonfinite_exit``)."""
    import time

    print("\n" + tables)
    (out / "tables.txt").write_text(tables + "\n")
    _write_json(out / "results.json", results)
    _write_results_csv(out / "results.csv", results)
    if args.json:
        _write_json(args.json, results)
    print(
        f"\nwrote {shown(out)}/: results.json, results.csv, tables.txt, manifest.json"
        + ("" if args.no_figures else ", figures/*.png")
        + (f" (and {shown(args.json)})" if args.json else "")
        + (f"; {shown(root / 'latest')} points at it" if root is not None else "")
        + f" in {time.perf_counter() - t_start:.0f} s"
    )
    return _nonfinite_exit(results)
