#!/usr/bin/env python
"""Train the low-level waypoint policy (SPEC section 4) with Brax PPO.

Examples:
  python train.py                                  # paper preset, the shipped recipe
  python train.py --preset smoke --out runs/smoke  # seconds, pipeline check
  python train.py --resume runs/paper-s0-...       # continue an interrupted run
  python train.py --seed 0 --export jaxsat/policies/ll_ppo   # (re)make the shipped policy
  python evaluate.py --policy runs/paper-s0-.../policy     # evaluate what you trained
  python train.py --task docking --rta docking3d-explicit-optimization   # another task

Training runs in float32 on every host CPU core as a separate XLA device (set in main()
before jax is imported; importing this module changes nothing). A run directory gets
run.json, metrics.jsonl (one line per eval) and an orbax checkpoint per eval; the final
policy is exported to --export (default <run>/policy). Compiled programs are cached in
~/.cache/jaxsat/xla/<cpu-key>/ (JAXSAT_CACHE_DIR sets another root, '' or --no-cache disables
it; delete the folder to clear it), so a second run skips the compile.

Installed as ``jaxsat-train``; ``train.py`` in a checkout is the same program.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import time
from pathlib import Path

from jaxsat import compile_cache  # imports no jax
from jaxsat.activity import doing
from jaxsat.cli.heartbeat import Heartbeat
from jaxsat.cli.output import export_dir_error
from jaxsat.cli.parser import OneLineParser
from jaxsat.cli.train_safe import add_safe_args, safe_arg_error, safe_overrides
from jaxsat.cli.training_process import (
    configure_process,
    device_count,
    exit_on_sigint,
    interrupt_line,
    on_interrupt,
)
from jaxsat.constants import DEFAULT_TASK
from jaxsat.locks import OutputLock
from jaxsat.training.config import (
    ACTIVATIONS,
    PRESETS,
    TASK_RECIPES,
    PPOConfig,
    get_preset,
    task_config_error,
    task_of,
)
from jaxsat.training.rundir import RunError, validate_run_dir

#: What the smoke preset is (said when it starts and after its export).
SMOKE_NOTE = (
    "note: the smoke preset is a pipeline check (a few thousand steps): its policy learns "
    "nothing and is not for use; train with the default preset (python train.py) for one"
)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="train.py",
        description="Train the low-level waypoint policy with Brax PPO (SPEC section 4).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="hyperparameter preset (default: the task's, paper for the waypoint task; a "
        "resumed run keeps the one it was started with)",
    )
    p.add_argument(
        "--task",
        choices=tuple(TASK_RECIPES),
        default=None,
        help="the task to train, a jaxsat.envs.make name (default waypoint; a resumed run keeps "
        "its own); it sets the default preset ("
        + ", ".join(f"{t}: {r.preset}" for t, r in TASK_RECIPES.items())
        + ")",
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="environment steps to train (default: the preset's)",
    )
    p.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="parallel training envs; must divide by the device count",
    )
    p.add_argument(
        "--num-evals",
        type=int,
        default=None,
        help="evals (= checkpoints) including the one at step 0",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random seed (default 0; a resumed run keeps its own)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run directory; must be new or empty (default runs/<preset>-s<seed>-<time>)",
    )
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="continue the run in DIR from its latest checkpoint",
    )
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="DIR",
        help="export the final policy here (default <run>/policy)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="allow --export to replace an existing exported policy",
    )
    p.add_argument(
        "--final-episodes",
        type=int,
        default=None,
        help="fresh random episodes to evaluate the final policy on "
        "(default 2000; smoke 64; 0 skips)",
    )
    compile_cache.add_option(p)
    n = p.add_argument_group("policy network")
    n.add_argument(
        "--activation",
        choices=ACTIVATIONS,
        default=None,
        help="hidden-layer activation of both networks (default: the preset's, swish)",
    )
    n.add_argument(
        "--obs-norm",
        choices=("on", "off"),
        default=None,
        help="brax's running per-dimension observation normalization (default: the preset's)",
    )
    d = p.add_argument_group(
        "training disturbances (NoisyPlant around the CW plant; evals noise-free)"
    )
    d.add_argument(
        "--train-accel-noise", type=float, default=None, help="m/s^2 per axis, held each step"
    )
    d.add_argument("--train-pos-noise", type=float, default=None, help="m per axis, observation")
    d.add_argument("--train-vel-noise", type=float, default=None, help="m/s per axis, observation")
    g = p.add_argument_group("environment (WaypointParams) overrides")
    g.add_argument("--eta", type=float, default=None, help="speed-limit factor")
    g.add_argument("--success-bonus", type=float, default=None, help="terminal success reward")
    g.add_argument("--step-cost", type=float, default=None, help="per-step cost")
    g.add_argument("--fuel-cost", type=float, default=None, help="reward weight of delta-v, s/m")
    g.add_argument(
        "--speed-cap",
        type=float,
        default=None,
        help="upper bound of the reward's speed limit, m/s (inf: the paper's reward)",
    )
    add_safe_args(p)
    return p


def _fail(parser: argparse.ArgumentParser, msg: str) -> None:
    parser.error(msg)  # prints usage + message to stderr, exits 2


def _check_args(parser: argparse.ArgumentParser, args, devices: int) -> None:
    """The checks that need nothing but the arguments and the device count."""
    if (msg := safe_arg_error(args)) is not None:
        _fail(parser, msg)
    if args.timesteps is not None and args.timesteps <= 0:
        _fail(parser, f"--timesteps must be a positive integer, got {args.timesteps}")
    if args.num_envs is not None and args.num_envs <= 0:
        _fail(parser, f"--num-envs must be a positive integer, got {args.num_envs}")
    if args.final_episodes is not None and args.final_episodes < 0:
        _fail(parser, f"--final-episodes must be >= 0, got {args.final_episodes}")
    if args.seed is not None and not 0 <= args.seed <= 2**32 - 1:
        _fail(parser, f"--seed must be an integer in [0, 2^32 - 1], got {args.seed}")
    if args.resume is not None and args.out is not None and args.out != args.resume:
        _fail(parser, "--out and --resume name different directories; give one")
    if args.resume is None and args.num_envs is not None and args.num_envs % devices:
        _fail(parser, f"--num-envs {args.num_envs} is not divisible by the {devices} devices")
    if args.task not in (None, DEFAULT_TASK):
        waypoint_only = {
            "--eta": args.eta,
            "--success-bonus": args.success_bonus,
            "--step-cost": args.step_cost,
            "--fuel-cost": args.fuel_cost,
            "--speed-cap": args.speed_cap,
        }
        for flag, v in waypoint_only.items():
            if v is not None:
                _fail(parser, f"{flag} is a waypoint-task parameter; --task {args.task} takes none")
    if args.resume is not None:
        changed = (args.activation, args.obs_norm, args.train_accel_noise)
        if any(v is not None for v in (*changed, args.train_pos_noise, args.train_vel_noise)):
            _fail(parser, "network and training-noise options cannot change a resumed run")


@dataclasses.dataclass
class _Plan:
    """What main() trains, settled before jax is imported."""

    config: PPOConfig
    run_dir: Path
    export_dir: Path
    env_overrides: dict
    task: str


def _plan(parser: argparse.ArgumentParser, args, devices: int) -> _Plan:
    """Validate the arguments, the run and export directories: plain Python, no compile."""
    _check_args(parser, args, devices)
    try:
        cfg = get_preset(
            args.preset or "paper",
            num_timesteps=args.timesteps,
            num_envs=args.num_envs,
            num_evals=args.num_evals,
            activation=args.activation,
            normalize_observations=None if args.obs_norm is None else args.obs_norm == "on",
            train_accel_noise=args.train_accel_noise,
            train_pos_noise=args.train_pos_noise,
            train_vel_noise=args.train_vel_noise,
            **safe_overrides(args),
        )
    except ValueError as e:
        _fail(parser, str(e))
    if args.resume is None and cfg.num_envs % devices:
        _fail(parser, f"--num-envs {cfg.num_envs} is not divisible by the {devices} devices")
    run_dir = args.resume or args.out
    if run_dir is None:
        seed = 0 if args.seed is None else args.seed
        run_dir = Path("runs") / f"{args.preset}-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        info = validate_run_dir(run_dir, resume=args.resume is not None)
    except RunError as e:
        _fail(parser, str(e))
    if info is None:
        args.seed = 0 if args.seed is None else args.seed
    else:
        if args.seed is not None and args.seed != info["seed"]:
            _fail(
                parser,
                f"--seed {args.seed}: a resumed run keeps its seed ({info['seed']} in "
                f"{Path(run_dir) / 'run.json'}); drop --seed",
            )
        args.seed = info["seed"]
        if args.task is not None and args.task != task_of(info):
            _fail(
                parser,
                f"--task {args.task}: a resumed run keeps its task ({task_of(info)} in "
                f"{Path(run_dir) / 'run.json'}); drop --task",
            )
        saved = info["ppo"]
        if saved["num_envs"] % devices:
            _fail(
                parser,
                f"run {run_dir} used num_envs {saved['num_envs']}, "
                f"not divisible by the {devices} devices here",
            )
        if args.timesteps is None:
            cfg = PPOConfig.from_json(saved)
    task = task_of(info) if info is not None else args.task or DEFAULT_TASK
    if (msg := task_config_error(task, cfg)) is not None:
        _fail(parser, msg)
    export_dir = args.export if args.export is not None else Path(run_dir) / "policy"
    own = Path(run_dir) / "policy"  # the run's own export: a resumed run replaces it
    mine = os.path.realpath(export_dir) == os.path.realpath(own)
    if (msg := export_dir_error(export_dir, args.overwrite, mine)) is not None:
        _fail(parser, msg)
    env_over = {
        "eta": args.eta,
        "success_bonus": args.success_bonus,
        "step_cost": args.step_cost,
        "fuel_cost": args.fuel_cost,
        "speed_cap": args.speed_cap,
    }
    env_over = {k: v for k, v in env_over.items() if v is not None}
    if env_over and args.resume is not None:
        _fail(parser, "environment overrides cannot change a resumed run")
    return _Plan(cfg, Path(run_dir), export_dir, env_over, task)


def _final_evaluation(policy, episodes: int, seed: int, env_params) -> dict:
    """The final policy on fresh random episodes and on the Exp-1 legs, printed."""
    from jaxsat.baseline import exp1_legs, run_baseline

    te = time.time()
    final = run_baseline(policy, episodes, seed=10_000 + seed, params=env_params)
    final.pop("paper", None)
    print(
        f"final policy on {episodes} fresh episodes: "
        f"success {100 * final['success_rate']:.2f}%, {final['time_per_m']:.3f} s/m, "
        f"path ratio {final['path_ratio']:.3f}, "
        f"mean time {final['time_s_mean']:.1f} s ({time.time() - te:.1f} s)"
    )
    tour = exp1_legs(policy, env_params)
    final["exp1_legs"] = tour
    print(
        f"Exp-1 legs: {tour['targets_reached']}/{len(tour['legs'])} targets, "
        f"{tour['time_s']:.0f} s, peak speed {tour['peak_speed']:.2f} m/s"
    )
    return final


def _final_task_evaluation(policy, task: str, episodes: int, seed: int) -> dict:
    """The final policy on fresh episodes of its task under the task's default parameters
    (whatever reward shaping it trained with; no filter), printed."""
    from jaxsat.envs.registry import make
    from jaxsat.training.task_eval import evaluate_task

    te = time.time()
    env = make(task)
    final = evaluate_task(policy, env, episodes, 10_000 + seed, TASK_RECIPES[task].success)
    ends = ", ".join(
        f"{k} {100 * final[f'{k}_rate']:.1f}%" for k in env.metric_names if k != "success"
    )
    print(
        f"final policy on {episodes} fresh {task} episodes (the task's defaults, no filter): "
        f"success {100 * final['success_rate']:.2f}% ({ends}), "
        f"mean length {final['episode_length_mean']:.1f} steps ({time.time() - te:.1f} s)"
    )
    return final


def _export_meta(argv, args, info: dict, res, *, devices: int, final: dict, run_dir) -> dict:
    """policy.json's description of the run (beside the network and controller blocks)."""
    if argv is None:
        command = "python " + shlex.join([Path(sys.argv[0]).name] + list(sys.argv[1:]))
    else:
        command = "python train.py " + shlex.join(argv)
    return {
        "command": command,
        "task": task_of(info),
        "preset": args.preset,
        "seed": int(info["seed"]),
        "ppo": info["ppo"],
        "env": info["env"],
        "devices": devices,
        "steps": int(res.steps),
        "wall_s": round(res.wall_s, 2),
        "final_eval_metrics": {
            k: v for k, v in res.metrics.items() if k.startswith("eval/episode_")
        },
        "final_fresh_episodes": final,
        "run_dir": str(run_dir),
    }


def main(argv=None) -> int:
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, exit_on_sigint)
    try:
        with Heartbeat():  # a status line while a compile or a training segment blocks
            return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _main(argv=None) -> int:
    rest = list(sys.argv[1:] if argv is None else argv)
    if rest[:1] == ["hl"]:  # the HL inspection planner (jaxsat.cli.train_hl)
        from jaxsat.cli.train_hl import main as hl_main

        on_interrupt(prog="train.py hl", resume="train.py hl --resume")
        return hl_main(rest[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.preset is None and args.resume is None:
        args.preset = TASK_RECIPES[args.task or DEFAULT_TASK].preset
    configure_process()
    devices = device_count()
    plan = _plan(parser, args, devices)
    on_interrupt(run_dir=plan.run_dir)
    if args.preset == "smoke":
        print(SMOKE_NOTE, flush=True)

    # --- training (imports jax/brax) --------------------------------------------------------
    from jaxsat._compat import quiet_brax_import

    compile_cache.configure(enabled=not args.no_cache)
    with doing("importing jax and brax"):
        quiet_brax_import()
        if plan.config.needs_x64:  # the RTA filter and the J2 plant under the lab
            import jax

            jax.config.update("jax_enable_x64", True)
        from jaxsat.envs.registry import task_params
        from jaxsat.training.ppo import train_ppo

    try:
        recipe_env = TASK_RECIPES[plan.task].train_env
        env_params = task_params(plan.task, **{**recipe_env, **plan.env_overrides})
    except ValueError as e:
        _fail(parser, str(e))
    t0 = time.time()
    try:
        res = train_ppo(
            plan.config,
            plan.run_dir,
            seed=args.seed,
            env_params=env_params,
            resume=args.resume is not None,
            preset=args.preset,
            task=plan.task,
        )
    except (RunError, ValueError, OSError) as e:  # CheckpointError, LockedError: ValueErrors
        print(f"train.py: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a SIGINT raised without the handler (main off the main thread)
        print(interrupt_line(), file=sys.stderr)
        return 130
    try:  # the run directory is this process's again while it exports (one writer)
        with OutputLock(plan.run_dir, "training run"):
            return _finish(argv, args, plan, res, devices, t0)
    except (ValueError, OSError) as e:  # LockedError, CheckpointError, a disk error
        print(f"train.py: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


def _finish(argv, args, plan: _Plan, res, devices: int, t0: float) -> int:
    """After training: the final evaluation, the export and run.json's record of it."""
    from jaxsat.envs.registry import task_params
    from jaxsat.identity import policy_ref
    from jaxsat.policy import ControllerConstants
    from jaxsat.training import checkpoints as ck

    info = json.loads((plan.run_dir / "run.json").read_text())
    task = task_of(info)
    trained_env = task_params(task, **ck.env_params_from_json(info["env"]))
    controller = ControllerConstants.of_task(trained_env)
    if res.params is None:
        print("train.py: nothing trained and no checkpoint to export", file=sys.stderr)
        return 1

    args.preset = info.get("preset", args.preset)  # a resumed run keeps its own preset
    # (None: a run started before run.json recorded it, resumed without --preset)
    final_eps = args.final_episodes
    if final_eps is None:
        final_eps = 64 if args.preset == "smoke" else 2000
    final = {}
    if final_eps > 0:
        policy = ck.policy_from_params(res.params, res.network_config, controller)
        if task == DEFAULT_TASK:
            final = _final_evaluation(policy, final_eps, int(info["seed"]), trained_env)
        else:
            final = _final_task_evaluation(policy, task, final_eps, int(info["seed"]))
    meta = _export_meta(argv, args, info, res, devices=devices, final=final, run_dir=plan.run_dir)
    ck.export_policy(plan.export_dir, res.params, res.network_config, meta, controller=controller)
    # the run's record of what it made: the exported policy's identity (jaxsat.identity)
    info["policy"] = policy_ref(ck.load_policy(plan.export_dir), str(plan.export_dir))
    (plan.run_dir / "run.json").write_text(json.dumps(info, indent=2))
    print(f"exported policy to {plan.export_dir} (total {time.time() - t0:.1f} s this call)")
    if args.preset == "smoke":
        print(SMOKE_NOTE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
