"""A task policy on fresh episodes of its task, without a filter: success and per-term counts.

    python scripts/task_policy_stats.py POLICY [POLICY ...] [--episodes 1000] [--seed 0]
        [--json OUT]

POLICY: an exported policy folder or a shipped policy's name (``docking_ppo``); its task is its
policy.json's ``task``. Each runs ``--episodes`` episodes of that task under the task's
default parameters (``jaxsat.envs.make(task)``), the starts drawn from ``--seed``
(``jaxsat.training.task_eval.evaluate_task``, float32, one program per network shape). Printed
per policy: the success rate, each end's rate and, for every reward term, the fraction of
steps and of episodes at which it is nonzero (docking: ``velocity_constraint``, the steps
above the speed limit v_lim = 0.2 + 2 n (d - 0.5) m/s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("policies", nargs="+")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be an integer >= 1, got {args.episodes}")

    from jaxsat.envs import make
    from jaxsat.training import checkpoints as ck
    from jaxsat.training.config import TASK_RECIPES, task_of
    from jaxsat.training.task_eval import evaluate_task

    out = {}
    for name in args.policies:
        pol = ck.load_policy(name)
        task = task_of(pol.meta)
        env = make(task)
        t0 = time.time()
        r = evaluate_task(pol, env, args.episodes, args.seed, TASK_RECIPES[task].success)
        r["task"], r["wall_s"] = task, round(time.time() - t0, 2)
        out[name] = r
        terms = "; ".join(
            f"{k} on {100 * r[f'{k}_steps'] / r['steps']:.2f}% of steps, "
            f"{100 * r[f'{k}_episodes'] / r['episodes']:.1f}% of episodes"
            for k in env.reward_terms
            if r[f"{k}_steps"]
        )
        print(
            f"{name} ({task}, {args.episodes} episodes, seed {args.seed}): success "
            f"{100 * r['success_rate']:.2f}%, mean length {r['episode_length_mean']:.1f} steps; "
            f"{terms} ({r['wall_s']:.1f} s)"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
