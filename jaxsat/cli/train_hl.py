"""train.py hl: train the high-level inspection planner with PPO (``jaxsat.training.hl_ppo``).

    python train.py hl                                   # the shipped recipe (~5-8 min, 2 cores)
    python train.py hl --seed 0 --export jaxsat/policies/hl_ppo   # (re)make the shipped planner
    python train.py hl --resume runs/hl-s0-<time>        # continue an interrupted run
    python evaluate.py inspection --planner ppo --hl-policy runs/hl-s0-<time>/policy

A run directory gets hl_run.json, metrics.jsonl (one line per iteration) and hl_checkpoint.npz
(weights, optimizer state, iteration: every --checkpoint-every iterations and at the end); the
final planner is exported to --export (default <run>/policy) and compared with the greedy and
assignment planners on --final-runs fresh episodes of the training plant.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

from jaxsat.activity import doing

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    from jaxsat.cli.parser import OneLineParser
    from jaxsat.constants import RTA_SETTINGS
    from jaxsat.training.hl_ppo import HLConfig

    d = HLConfig()
    p = OneLineParser(
        prog="train.py hl",
        description="Train the HL inspection planner (PPO over the semi-MDP, SPEC section 9).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=d.iterations,
        help=f"PPO iterations (default {d.iterations})",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=d.episodes,
        help=f"inspection episodes per iteration (default {d.episodes})",
    )
    p.add_argument("--plant", default=d.plant, help=f"training plant preset (default {d.plant})")
    p.add_argument(
        "--rta",
        default=d.rta,
        choices=RTA_SETTINGS,
        help=f"RTA filter during training (default {d.rta})",
    )
    p.add_argument(
        "--geometry-spread",
        type=float,
        default=d.geometry_spread,
        help=f"random semi-axis factor U(1 -+ s) per episode (default {d.geometry_spread})",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=d.checkpoint_every,
        help=f"iterations between checkpoints (default {d.checkpoint_every})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random seed (default 0; a resumed run keeps its own)",
    )
    p.add_argument(
        "--ll-policy",
        default=None,
        help="LL policy (default: the shipped ll_ppo; a resumed run: the one it was started with)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run directory; must be new or empty (default runs/hl-s<seed>-<time>)",
    )
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="continue the run in DIR from its checkpoint",
    )
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="DIR",
        help="export the final planner here (default <run>/policy)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="allow --export to replace an existing exported planner",
    )
    p.add_argument(
        "--final-runs",
        type=int,
        default=64,
        help="fresh episodes comparing the planner with greedy and assign (0 skips)",
    )
    from jaxsat import compile_cache  # imports no jax

    compile_cache.add_option(p)
    return p


def _plan(p, args):
    """(config, run dir, seed, the saved hl_run.json or None, the export folder), before
    anything compiles."""
    from jaxsat.cli.output import export_dir_error
    from jaxsat.plants.registry import PLANT_NAMES
    from jaxsat.training.hl_ppo import RUN, HLConfig

    if args.plant not in PLANT_NAMES:
        p.error(f"--plant must be one of {', '.join(PLANT_NAMES)}, got {args.plant!r}")
    if args.final_runs < 0:
        p.error(f"--final-runs must be >= 0, got {args.final_runs}")
    if args.seed is not None and not 0 <= args.seed <= 2**32 - 1:
        p.error(f"--seed must be an integer in [0, 2^32 - 1], got {args.seed}")
    if args.resume is not None:
        if args.out is not None and args.out != args.resume:
            p.error("--out and --resume name different directories; give one")
        f = args.resume / RUN
        if not f.is_file():
            p.error(f"--resume {args.resume}: no {RUN} there (not an HL run directory)")
        try:
            saved = json.loads(f.read_text())
            cfg = HLConfig(**{**saved["config"], "hidden": tuple(saved["config"]["hidden"])})
            seed = int(saved["seed"])
        except (OSError, ValueError, TypeError, KeyError) as e:
            p.error(
                f"--resume {args.resume}: {f} is unreadable or malformed ({type(e).__name__}: {e})"
            )
        if args.seed is not None and args.seed != seed:
            p.error(
                f"--seed {args.seed}: a resumed run keeps its seed ({seed} in {f}); drop --seed"
            )
        run = args.resume
    else:
        saved = None
        try:
            cfg = HLConfig(
                iterations=args.iterations,
                episodes=args.episodes,
                plant=args.plant,
                rta=args.rta,
                geometry_spread=args.geometry_spread,
                checkpoint_every=args.checkpoint_every,
            )
        except ValueError as e:
            p.error(str(e))
        seed = 0 if args.seed is None else args.seed
        run = args.out or Path("runs") / f"hl-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
        if run.exists() and not run.is_dir():
            p.error(f"--out {run} exists and is not a directory")
        if run.exists() and any(run.iterdir()):
            p.error(f"--out {run} is not empty (use --resume {run} to continue it)")
    export = args.export if args.export is not None else run / "policy"
    mine = os.path.realpath(export) == os.path.realpath(run / "policy")  # the run's own
    if (msg := export_dir_error(export, args.overwrite, mine)) is not None:
        p.error(msg)
    return cfg, run, seed, saved, export


def _ll_policy(p, args, saved):
    """The LL policy (loaded before anything compiles; one line if it cannot be) and its name:
    --ll-policy, else a resumed run's own, else the shipped ll_ppo."""
    from jaxsat.identity import DEFAULT_POLICY_NAME
    from jaxsat.inspection.hl_export import HL_FORMAT
    from jaxsat.training.checkpoints import load_policy

    name = args.ll_policy
    if name is None and saved is not None and isinstance(saved.get("ll_policy"), dict):
        name = saved["ll_policy"].get("name") or None
    name = name or DEFAULT_POLICY_NAME
    try:
        return load_policy(name), name
    except ValueError as e:
        if HL_FORMAT in str(e):
            p.error(f"--ll-policy {name} is an HL planner, not a low-level policy")
        p.error(f"--ll-policy {name}: {e}")


def _compare(cfg, planner, ll_policy, runs: int, seed: int) -> dict:
    from jaxsat.inspection.runner import make_planner, run_inspection_batch, summarize_inspection

    out = {}
    for name, pl in (
        ("ppo", planner),
        ("greedy", make_planner("greedy")),
        ("assign", make_planner("assign")),
    ):
        rta = None if cfg.rta == "off" else cfg.rta
        res = run_inspection_batch(cfg.plant, ll_policy, pl, rta=rta, runs=runs, seed=seed)
        m = summarize_inspection(res)
        keep = ("coverage", "coverage_min", "coverage_time_s", "coverage_time_s_sd", "delta_v")
        out[name] = {k: m[k] for k in keep}
        print(
            f"  {name:>6}: coverage min {m['coverage_min']:.3f}, time to full coverage "
            f"{m['coverage_time_s']:.1f} s (sd {m['coverage_time_s_sd']:.1f}), "
            f"delta-v {m['delta_v']:.1f} m/s",
            flush=True,
        )
    return out


def main(argv=None) -> int:
    from jaxsat.cli.training_process import configure_process, on_interrupt

    p = build_parser()
    args = p.parse_args(argv)
    cfg, run_dir, seed, saved, export = _plan(p, args)
    on_interrupt(run_dir=run_dir)
    configure_process()
    from jaxsat import compile_cache

    compile_cache.configure(enabled=not args.no_cache)
    import jax

    jax.config.update("jax_enable_x64", True)  # the RTA filter computes in float64
    from jaxsat.inspection.hl_export import export_hl_policy, load_hl_policy
    from jaxsat.sharding import batch_mesh
    from jaxsat.training.hl_ppo import train_hl

    ll, ll_name = _ll_policy(p, args, saved)
    t0 = time.time()
    try:
        with doing("HL training: set-up and checkpoints"):  # iterations say their own
            res = train_hl(
                cfg,
                run_dir,
                ll_policy=ll,
                ll_policy_name=ll_name,
                seed=seed,
                resume=args.resume is not None,
                mesh=batch_mesh(),
            )
    except (ValueError, OSError) as e:  # a resume under another LL policy, a disk error
        print(f"train.py hl: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a SIGINT raised without train.py's handler
        from jaxsat.cli.training_process import interrupt_line

        print(interrupt_line(), file=sys.stderr)
        return 130
    print(
        f"trained in {res['wall_s']:.1f} s ({cfg.iterations} iterations x {cfg.episodes} "
        f"episodes, compile included)",
        flush=True,
    )
    last = res["history"][-1] if res["history"] else {}
    cmd = "python train.py " + shlex.join(["hl", *(sys.argv[2:] if argv is None else argv)])
    meta = {
        "command": cmd,
        "seed": seed,
        "config": cfg.to_json(),
        "wall_s": round(res["wall_s"], 1),
        "devices": jax.device_count(),
        "final_iteration": last,
        "keep_out": 60.0,
        "ll_policy": ll_name,
        "ll_policy_digest": ll.digest,
        "run_dir": str(run_dir),
    }
    export_hl_policy(export, res["params"], meta)
    if args.final_runs:
        print(f"final comparison on {args.final_runs} fresh episodes ({cfg.plant}, RTA {cfg.rta}):")
        meta["final_comparison"] = _compare(
            cfg, load_hl_policy(export), ll, args.final_runs, 10_000 + seed
        )
        export_hl_policy(export, res["params"], meta)
    print(f"exported the HL planner to {export} (total {time.time() - t0:.1f} s this call)")
    return 0
