"""HL planner training throughput: training time, HL episodes/s and LL steps/s inside it.

Reads a finished ``train.py hl`` run (its hl_run.json and metrics.jsonl), or runs a fresh
short one (``--iterations``, default 6, in a temporary folder, in this process, on every host
core as its own device), and prints:

- wall time of the training (compile included) and iterations x episodes trained;
- the first iteration (rollout + update compile) and the median steady iteration;
- HL episodes/s: whole inspection episodes per second of rollout (median over iterations 2..);
- LL agent-steps/s: simulated ticks of running episodes x agents per second of rollout
  (each tick of an agent is one LL policy call, one RTA filter solve and one plant step);
- decisions (HL steps) per episode.

Usage: python benchmarks/hl_train.py [--run runs/hl-ship] [--iterations 6] [--episodes 128]
The machine may be shared: report the load average with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def report(history: list[dict], wall: float, cfg: dict) -> str:
    steady = history[1:] or history
    keys = ("episodes_per_s", "ll_agent_steps_per_s", "rollout_s", "update_s")
    med = {k: statistics.median(h[k] for h in steady) for k in keys}
    first = history[0]["rollout_s"] + history[0]["update_s"]
    dec = statistics.median(h["decisions"] for h in history)
    last = history[-1]
    return "\n".join(
        [
            f"training: {len(history)} iterations x {cfg['episodes']} episodes "
            f"({len(history) * cfg['episodes']} episodes) in {wall:.1f} s, compile included",
            f"first iteration (compile): {first:.1f} s; steady iteration: rollout "
            f"{med['rollout_s']:.2f} s + update {med['update_s']:.2f} s (medians)",
            f"HL episodes/s (rollout, median): {med['episodes_per_s']:.1f}",
            f"LL agent-steps/s inside HL training (median): {med['ll_agent_steps_per_s']:,.0f}",
            f"HL decisions per episode (median): {dec:.1f}; last iteration's stochastic "
            f"coverage time {last['coverage_time_s']:.1f} s",
        ]
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, default=None, help="a finished train.py hl run folder")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=128)
    args = ap.parse_args(argv)
    if args.run is not None:
        info = json.loads((args.run / "hl_run.json").read_text())
        hist = [json.loads(x) for x in (args.run / "metrics.jsonl").read_text().splitlines()]
        print(f"run {args.run}")
        print(report(hist, info["wall_s"], info["config"]))
        return 0
    from jaxsat.cli.training_process import configure_process

    configure_process()
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxsat
    from jaxsat.sharding import batch_mesh
    from jaxsat.training.hl_ppo import HLConfig, train_hl

    cfg = HLConfig(iterations=args.iterations, episodes=args.episodes)
    with tempfile.TemporaryDirectory() as d:
        res = train_hl(
            cfg, d, ll_policy=jaxsat.load_policy(), mesh=batch_mesh(), log=lambda s: None
        )
    print(f"devices: {jax.device_count()}, load average {os.getloadavg()[0]:.1f}")
    print(report(res["history"], res["wall_s"], cfg.to_json()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
