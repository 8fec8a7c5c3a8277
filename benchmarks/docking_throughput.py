"""Task env steps per CPU-second: jaxsat batched and single-env gym beside safe-autonomy-sims.

    python benchmarks/docking_throughput.py [--tasks docking inspection ...] [--envs 1024 16384]
                                            [--steps 200] [--repeats 3] [--seconds 5]
                                            [--no-peer] [--json OUT]

Rows (uniform random actions in [-1, 1]^3, as the peer's own benchmark runs; an ended episode
restarts at once from a fresh start):
- jaxsat batched: ``make(task)`` (float32; --tasks: docking, inspection,
  weighted-inspection), N envs in one jit(scan(vmap(step))) of --steps steps, fresh starts
  from counter-hashed uniforms (``reset_from_uniform``); median over --repeats runs after a
  compile run;
- jaxsat gym: ``jaxsat.gym.TaskGymEnv(task)``, one env, ``action_space.sample()``, a host
  round trip per step;
- jaxsat multi-docking: ``make("multi-docking", num_deputies=2)`` batched as above (an env
  step moves both deputies);
- peer: safe-autonomy-sims 4.2.3 ``Docking-v0``, ``Inspection-v0``, ``WeightedInspection-v0``
  and its PettingZoo ``MultiDockingEnv`` with 2 deputies (``benchmarks/peer_bench.py
  docking-env`` / ``inspection-env [--weighted]`` / ``multidocking-env`` in its venv
  .benchvenvs/sas, installed once as ``benchmarks/run.py --peers`` does).
Each rate is env steps per CPU-second of its process (``time.process_time``: every thread's
CPU time, so a rate does not depend on how many cores the run spread over) and per wall
second. The machine may be shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from peer_parity import _cpu, _load
from run import ROOT, ensure_peer

from jaxsat.envs import make
from jaxsat.envs.sampling import hash_uniform
from jaxsat.envs.wrappers import replace_done
from jaxsat.gym import TaskGymEnv

HERE = Path(__file__).resolve().parent


def batched_runner(n_envs: int, steps: int, deputies: int = 0, task: str = "docking"):
    """run(seed) -> total reward of n_envs envs over `steps` steps with fresh auto-reset
    (deputies > 0: multi-docking with that many deputies, else `task`)."""
    env = make("multi-docking", num_deputies=deputies) if deputies else make(task)
    one = env.single if deputies else env
    shape = (deputies, 3) if deputies else (3,)
    ids = jnp.arange(n_envs, dtype=jnp.uint32)
    # fresh episodes made per step: as training's auto-reset does (FreshAutoResetWrapper)
    frac = getattr(one, "reset_budget_fraction", None)
    budget = None if frac is None else max(1, int(n_envs * frac))
    key0 = jax.random.PRNGKey(0)  # the CW plant is deterministic: the loop key is unused

    def fresh(seed, count):
        if not deputies:  # one key for every episode (inspection: its k-means draws)
            u = hash_uniform(seed, count, env.uniforms_per_episode)
            return jax.vmap(env.reset_from_uniform, in_axes=(0, None))(u, key0)
        u = hash_uniform(seed, count, 6 * deputies).reshape((count.shape[0], deputies, 6))
        starts = jax.vmap(jax.vmap(one.start_from_uniform))(u)
        return jax.vmap(env.reset_to, in_axes=(0, None))(starts, key0)

    @jax.jit
    def run(seed):
        seeds = ids + jnp.uint32(n_envs) * seed
        count = jnp.zeros(n_envs, jnp.uint32)
        s = fresh(seeds, count)

        def body(carry, t):
            s, count = carry
            a = 2.0 * hash_uniform(seeds ^ jnp.uint32(0xA5A5A5A5), t, 3 * max(deputies, 1)) - 1.0
            a = a.reshape((n_envs,) + shape)
            s = jax.vmap(env.step)(s, a)
            done = s.done > 0
            count = count + done.astype(jnp.uint32)
            s2 = replace_done(done, lambda rows: fresh(seeds[rows], count[rows]), s, budget)
            return (s2, count), (s.reward.sum(), done.sum())

        _, (r, d) = jax.lax.scan(body, (s, count), jnp.arange(steps, dtype=jnp.uint32))
        return r.sum(), d.sum()

    def go(seed):
        return jax.block_until_ready(run(jnp.uint32(seed)))

    return go


def timed(fn, repeats: int) -> tuple[float, float, list]:
    """Median wall and CPU seconds of fn(i) over repeats after a warm-up call, and the outputs."""
    fn(0)
    wall, cpu, outs = [], [], []
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        outs.append(fn(i + 1))
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), outs


def gym_rate(seconds: float, repeats: int, task: str = "docking") -> dict:
    env = TaskGymEnv(task)
    env.reset(seed=0)
    env.action_space.seed(0)

    def chunk():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        return 100

    for _ in range(5):
        chunk()
    rates, cpu_rates = [], []
    for _ in range(repeats):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while (el := time.perf_counter() - t0) < seconds:
            n += chunk()
        rates.append(n / el)
        cpu_rates.append(n / (time.process_time() - c0))
    return {"rate": statistics.median(rates), "cpu_rate": statistics.median(cpu_rates)}


#: the peer's benchmark of each task (peer_bench.py)
PEER_BENCH = {
    "docking": ["docking-env"],
    "inspection": ["inspection-env"],
    "weighted-inspection": ["inspection-env", "--weighted"],
}


def peer_rate(seconds: float, repeats: int, which: str = "docking-env") -> dict:
    py, why = ensure_peer("sas", lambda s: print(s, file=sys.stderr, flush=True))
    if py is None:
        return {"status": why}
    which = PEER_BENCH.get(which, [which])
    cmd = [str(py), str(HERE / "peer_bench.py"), *which, "--seconds", str(seconds)]
    p = subprocess.run(cmd + ["--repeats", str(repeats)], capture_output=True, text=True, cwd=ROOT)
    if p.returncode:
        return {"status": f"run failed ({p.stderr.strip()[-200:]})"}
    return {"status": "ok", **json.loads(p.stdout.strip().splitlines()[-1])}


TASKS = ("docking", "inspection", "weighted-inspection")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    ap.add_argument("--envs", type=int, nargs="+", default=[1024, 16384])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=5.0, help="window of the single-env rows")
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    res = {"cpu": _cpu(), "load_before": _load(), "jax": jax.__version__, "rows": [], "peer": {}}
    for task in a.tasks:
        if not a.no_peer:
            res["peer"][task] = peer_rate(a.seconds, a.repeats, task)
        for n in a.envs:
            wall, cpu, outs = timed(batched_runner(n, a.steps, task=task), a.repeats)
            ends = int(np.median([int(o[1]) for o in outs]))
            row = {"task": task, "what": f"jaxsat {task} batched N={n}"}
            row.update(cpu_rate=n * a.steps / cpu, rate=n * a.steps / wall, episodes_ended=ends)
            res["rows"].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
        g = gym_rate(a.seconds, a.repeats, task)
        res["rows"].append({"task": task, "what": f"jaxsat {task} gym (1 env)", **g})
        print(json.dumps(res["rows"][-1]), file=sys.stderr, flush=True)
    if "docking" in a.tasks:
        for n in a.envs:
            wall, cpu, _ = timed(batched_runner(n, a.steps, deputies=2), a.repeats)
            row = {"task": "multi-docking", "what": f"jaxsat multi-docking (2 deputies) N={n}"}
            row.update(cpu_rate=n * a.steps / cpu, rate=n * a.steps / wall)
            res["rows"].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
        if not a.no_peer:
            res["peer"]["multi-docking"] = peer_rate(a.seconds, a.repeats, "multidocking-env")
    res["load_after"] = _load()
    print(f"CPU {res['cpu']}; jax {res['jax']}")
    print(f"load before: {res['load_before']}\nload after:  {res['load_after']}")

    def ok(p):
        return p.get("cpu_rate") if p and p.get("status") == "ok" else None

    print("| run | env steps / CPU-s | env steps / wall-s | / peer (CPU-s) |")
    print("|---|---|---|---|")
    for row in res["rows"]:
        ref = ok(res["peer"].get(row["task"]))
        ratio = f"{row['cpu_rate'] / ref:,.0f}x" if ref else "-"
        print(f"| {row['what']} | {row['cpu_rate']:,.0f} | {row['rate']:,.0f} | {ratio} |")
    for task, p in res["peer"].items():
        if ok(p):
            print(f"| {p['tool']} {p['what']} | {p['cpu_rate']:,.1f} | {p['rate']:,.1f} | 1x |")
        else:
            print(f"| safe-autonomy-sims {task} | {p['status']} | | |")
    if a.json:
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
