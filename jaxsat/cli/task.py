"""``evaluate.py task NAME [--policy P] [--episodes N] [--json OUT] [--rta R]``: episodes of a
registered task (``jaxsat.envs.episodes``), the success rate and the task's metrics."""

from __future__ import annotations

import time

from jaxsat.cli.common import _positive_int, _seed, _write_json, no_cache
from jaxsat.cli.output import check_file_target


def rta_value(v: str) -> str:
    """argparse type of --rta: off, a preset or a zoo filter name (one-line error)."""
    import argparse

    from jaxsat.rta.zoo.registry import rta_setting

    try:
        return rta_setting(v)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).replace("--rta must be", "must be")) from None


def default_policy(task: str, given: str | None) -> str:
    """The --policy to load: the given one, else the task's shipped default (ValueError when
    the task ships none)."""
    from jaxsat.envs.episodes import DEFAULT_POLICIES, EPISODE_TASKS

    if task not in EPISODE_TASKS:
        raise ValueError(f"task must be one of {', '.join(EPISODE_TASKS)}, got {task!r}")
    if given is not None:
        return given
    name = DEFAULT_POLICIES.get(task)
    if name is None:
        raise ValueError(
            f"task {task!r} has no shipped policy: give --policy (a policy folder or training "
            f"run trained on task {task!r})"
        )
    return name


def cmd_task(args) -> int:
    check_file_target(args.json, args.overwrite)
    name = default_policy(args.task, args.policy)
    from jaxsat.envs.episodes import (
        check_policy_task,
        episode_filter,
        run_episodes,
        summarize_episodes,
    )
    from jaxsat.identity import policy_ref
    from jaxsat.training.checkpoints import load_policy

    filt = episode_filter(args.rta, args.task)  # a filter the task cannot take: refused here
    policy = load_policy(name)
    check_policy_task(policy, args.task, name=name)
    t0 = time.perf_counter()
    res = run_episodes(args.task, policy, episodes=args.episodes, seed=args.seed, rta=filt)
    el = time.perf_counter() - t0
    s = summarize_episodes(res)
    print(
        f"task {args.task}: success rate {s['success_rate']:.4f} over {s['episodes']} episodes "
        f"(policy {name}, RTA {args.rta or 'off'}, seed {args.seed}; {el:.1f} s)"
    )
    for k, v in s.items():
        if k.startswith("mean_"):
            print(f"  {k[5:]:>28}: {v:.6g}")
    if args.json:
        s.update(
            task=args.task,
            rta=args.rta or "off",
            seed=args.seed,
            policy=policy_ref(policy, name),
            per_episode={k: v.tolist() for k, v in res.items()},
        )
        _write_json(args.json, s)
        print(f"wrote {args.json}")
    return 0


def add_task_parser(sub) -> None:
    t = sub.add_parser(
        "task",
        help="episodes of a registered task (docking, ...): success rate and metrics",
        description="Fresh episodes of a task of the registry (jaxsat.envs.make) under a "
        "policy and an optional RTA filter; prints the success rate and the task's metrics.",
    )
    t.add_argument("task", help="task name: waypoint, docking, multi-docking")
    t.add_argument(
        "--policy",
        default=None,
        help="policy folder, training run folder or shipped name trained on this task "
        "(default: the task's shipped policy, where it has one)",
    )
    t.add_argument(
        "--episodes", type=_positive_int("--episodes"), default=100, help="episodes (default 100)"
    )
    t.add_argument("--seed", type=_seed, default=0, help="episode seed (default 0)")
    t.add_argument("--json", default=None, metavar="OUT", help="also write the results here")
    t.add_argument("--overwrite", action="store_true", help="allow replacing an existing --json")
    t.add_argument(
        "--rta",
        type=rta_value,
        default=None,
        metavar="R",
        help="off (default), an RTA zoo filter name (docs/rta.md) or, on the waypoint task, a "
        "preset of the paper's filter (pure, default, robust: the zoo's lincs)",
    )
    no_cache(t)
    t.set_defaults(fn=cmd_task)
