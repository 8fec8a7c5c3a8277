"""Peer tools, timed inside their own virtual environments (run by benchmarks/run.py --peers).

    .benchvenvs/sas/bin/python benchmarks/peer_bench.py docking-env [--seconds 5] [--repeats 3]
    .benchvenvs/sas/bin/python benchmarks/peer_bench.py multidocking-env [--seconds 5]
    .benchvenvs/rta/bin/python benchmarks/peer_bench.py rta-filter  [--seconds 5] [--repeats 3]

docking-env: safe-autonomy-sims' gymnasium ``Docking-v0`` (CW docking, one env), uniform random
actions, reset on episode end; env steps/s. multidocking-env: the same for its PettingZoo
``MultiDockingEnv`` with 2 deputies (a step moves both). rta-filter: run-time-assurance's
``Docking3dExplicitOptimizationRTA.filter_control`` on random docking states (positions within
1 km, speeds within 2 m/s) and random desired thrusts; filter calls/s (one deputy per call).
Each: a warm-up (its JIT compiles) and then the median over repeats of a timed window.

    .benchvenvs/sas/bin/python benchmarks/peer_bench.py docking-trace --seeds 50 --steps 200

docking-trace (for benchmarks/peer_parity.py): per seed s, ``Docking-v0`` reset(seed=s), then
up to --steps uniform actions in [-a, a]^3 (a = --action-scale; float32, drawn from
``np.random.default_rng(10_000 + s)``) until the episode ends (--near: the deputy is first
placed 1-4 m out along its start direction, closing at 0.02-0.4 m/s, so episodes dock or
crash): the start state, the actions, and per step the deputy's float64 state, the
observation, the reward, terminated, truncated and the status. multidocking-trace: the same
for the PettingZoo ``MultiDockingEnv`` (--agents deputies; actions (agents, 3) per step).
Prints one JSON line. Uses only the peer's own packages and numpy.

    .benchvenvs/sas/bin/python benchmarks/peer_bench.py inspection-trace --seeds 50 --steps 200
    .benchvenvs/sas/bin/python benchmarks/peer_bench.py inspection-env [--weighted]

inspection-trace (--weighted: ``WeightedInspection-v0``): as docking-trace for
``Inspection-v0``, with the global ``np.random`` (the peer's k-means draws) seeded with s too;
--near places the deputy 16-40 m out, closing at 0.1-0.4 m/s. Per run also the Sun angle (and
the priority vector) of the reset and per step the inspected count (and weight).
inspection-env: env steps/s of ``Inspection-v0`` (or the weighted one) as docking-env.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np


def _measure(fn, seconds: float, repeats: int, tool: str, what: str) -> dict:
    """Warm fn up (5 calls), then its calls per wall second (``rate``) and per CPU second of
    this process (``cpu_rate``) over `repeats` windows of `seconds` -> result row.

    fn() does a chunk of work and returns how many operations it did.
    """
    for _ in range(5):
        fn()
    rates, cpu_rates = [], []
    for _ in range(repeats):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while (el := time.perf_counter() - t0) < seconds:
            n += fn()
        rates.append(n / el)
        cpu_rates.append(n / max(time.process_time() - c0, 1e-9))
    return {
        "tool": tool,
        "what": what,
        "rate": statistics.median(rates),
        "rates": rates,
        "cpu_rate": statistics.median(cpu_rates),
        "python": sys.version.split()[0],
    }


def docking_env(seconds: float, repeats: int) -> dict:
    import gymnasium
    import safe_autonomy_sims
    import safe_autonomy_sims.gym  # noqa: F401  (registers Docking-v0)

    env = gymnasium.make("Docking-v0")
    env.reset(seed=0)
    env.action_space.seed(0)

    def chunk():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        return 100

    tool = f"safe-autonomy-sims {getattr(safe_autonomy_sims, '__version__', '4.2.3')}"
    return _measure(chunk, seconds, repeats, tool, "Docking-v0 env steps/s (1 env)")


def multidocking_env(seconds: float, repeats: int) -> dict:
    from safe_autonomy_sims.pettingzoo import MultiDockingEnv

    env = MultiDockingEnv(num_agents=2)
    env.reset(seed=0)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    for i, sp in enumerate(spaces.values()):
        sp.seed(i)

    def chunk():
        for _ in range(100):
            env.step({a: spaces[a].sample() for a in env.agents})
            if not env.agents:
                env.reset()
        return 100

    return _measure(
        chunk, seconds, repeats, "safe-autonomy-sims 4.2.3", "MultiDocking (2 deputies) steps/s"
    )


def rta_filter(seconds: float, repeats: int) -> dict:
    import importlib.metadata

    from run_time_assurance.zoo.cwh.docking_3d import Docking3dExplicitOptimizationRTA

    rta = Docking3dExplicitOptimizationRTA()
    rng = np.random.default_rng(0)
    states = np.concatenate(
        [rng.uniform(-1000, 1000, (256, 3)), rng.uniform(-2, 2, (256, 3))], axis=1
    )
    desired = rng.uniform(-1, 1, (256, 3))
    i = [0]

    def chunk():
        for _ in range(20):
            k = i[0] % 256
            rta.filter_control(states[k], 1.0, desired[k])
            i[0] += 1
        return 20

    tool = f"run-time-assurance {importlib.metadata.version('run-time-assurance')}"
    return _measure(
        chunk, seconds, repeats, tool, "Docking3dExplicitOptimizationRTA.filter_control calls/s"
    )


def docking_trace(seeds: int, steps: int, scale: float = 1.0, near: bool = False) -> dict:
    import importlib.metadata

    import gymnasium
    import safe_autonomy_sims.gym  # noqa: F401  (registers Docking-v0)

    env = gymnasium.make("Docking-v0").unwrapped
    runs = []
    for seed in range(seeds):
        env.reset(seed=seed)
        rng = np.random.default_rng(10_000 + seed)
        if near:  # 1-4 m out along the reset's direction, closing at 0.02-0.4 m/s
            e = env.deputy.position / np.linalg.norm(env.deputy.position)
            d, v = rng.uniform(1.0, 4.0), rng.uniform(0.02, 0.4)
            env.deputy.state = np.concatenate([d * e, -v * e])
        start = env.deputy.state.tolist()
        acts, states, obs, rew, term, trunc = [], [], [], [], [], []
        status = "Running"
        for _ in range(steps):
            a = (scale * rng.uniform(-1.0, 1.0, 3)).astype(np.float32)
            o, r, te, tr, info = env.step(a)
            acts.append(a.tolist())
            states.append(env.deputy.state.tolist())
            obs.append(np.asarray(o, np.float64).tolist())
            rew.append(float(r))
            term.append(bool(te))
            trunc.append(bool(tr))
            status = info["status"]
            if te or tr:
                break
        runs.append(
            {
                "seed": seed,
                "start": start,
                "actions": acts,
                "states": states,
                "obs": obs,
                "reward": rew,
                "terminated": term,
                "truncated": trunc,
                "status": status if (term[-1] or trunc[-1]) else "Running",
            }
        )
    versions = {
        k: importlib.metadata.version(k)
        for k in ("safe-autonomy-sims", "safe-autonomy-simulation", "gymnasium", "numpy", "scipy")
    }
    return {"versions": versions, "python": sys.version.split()[0], "runs": runs}


def multidocking_trace(
    seeds: int, steps: int, scale: float = 1.0, near: bool = False, agents: int = 2
) -> dict:
    import importlib.metadata

    from safe_autonomy_sims.pettingzoo import MultiDockingEnv

    runs = []
    for seed in range(seeds):
        # a fresh env per episode: the peer never resets its per-agent status
        # (multidocking_v0.py:193, not in reset), so a reused one reports stale statuses
        env = MultiDockingEnv(num_agents=agents)
        env.reset(seed=seed)
        rng = np.random.default_rng(10_000 + seed)
        names = list(env.possible_agents)
        if near:  # as docking-trace --near, per deputy
            for a in names:
                dep = env.deputies[a]
                e = dep.position / np.linalg.norm(dep.position)
                d, v = rng.uniform(1.0, 4.0), rng.uniform(0.02, 0.4)
                dep.state = np.concatenate([d * e, -v * e])
        start = [env.deputies[a].state.tolist() for a in names]
        acts, states, obs, rew, term, trunc = [], [], [], [], [], []
        status = ["Running"] * agents
        for _ in range(steps):
            a = (scale * rng.uniform(-1.0, 1.0, (agents, 3))).astype(np.float32)
            o, r, te, tr, info = env.step({n: a[i] for i, n in enumerate(names)})
            acts.append(a.tolist())
            states.append([env.deputies[n].state.tolist() for n in names])
            obs.append([np.asarray(o[n], np.float64).tolist() for n in names])
            rew.append([float(r[n]) for n in names])
            term.append([bool(te[n]) for n in names])
            trunc.append([bool(tr[n]) for n in names])
            status = [info[n]["status"] for n in names]
            if not env.agents:
                break
        runs.append(
            {
                "seed": seed,
                "start": start,
                "actions": acts,
                "states": states,
                "obs": obs,
                "reward": rew,
                "terminated": term,
                "truncated": trunc,
                "status": status,
                "ended": not env.agents,
            }
        )
    versions = {k: importlib.metadata.version(k) for k in ("safe-autonomy-sims", "pettingzoo")}
    return {"versions": versions, "python": sys.version.split()[0], "runs": runs}


def _inspection_env(weighted: bool):
    import gymnasium
    import safe_autonomy_sims.gym  # noqa: F401  (registers the gym ids)

    return gymnasium.make("WeightedInspection-v0" if weighted else "Inspection-v0").unwrapped


def inspection_env(seconds: float, repeats: int, weighted: bool = False) -> dict:
    env = _inspection_env(weighted)
    env.reset(seed=0)
    env.action_space.seed(0)

    def chunk():
        for _ in range(10):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        return 10

    what = "WeightedInspection-v0" if weighted else "Inspection-v0"
    return _measure(chunk, seconds, repeats, "safe-autonomy-sims 4.2.3", f"{what} steps/s")


def inspection_trace(seeds: int, steps: int, scale: float, near: bool, weighted: bool) -> dict:
    import importlib.metadata

    env = _inspection_env(weighted)
    runs = []
    for seed in range(seeds):
        np.random.seed(seed)  # noqa: NPY002  (the peer's k-means draws use the global one)
        env.reset(seed=seed)
        rng = np.random.default_rng(10_000 + seed)
        if near:  # 16-40 m out along the reset's direction, closing at 0.1-0.4 m/s
            e = env.deputy.position / np.linalg.norm(env.deputy.position)
            d, v = rng.uniform(16.0, 40.0), rng.uniform(0.1, 0.4)
            env.deputy.state = np.concatenate([d * e, -v * e])
            pts = env.chief.inspection_points
            for p in pts.points.values():  # the reset's inspection, from the new start
                p.inspected, p.inspector = False, None
            env.deputy.camera.state = np.concatenate(
                [env.deputy.position, env.deputy.velocity, env.deputy.orientation,
                 env.deputy.angular_velocity]
            )  # fmt: skip
            env.simulator._update_inspected()
            pts.clusters = None
        pts = env.chief.inspection_points
        start = env.deputy.state.tolist()
        run = {"seed": seed, "start": start, "sun": env.sun.theta}
        run["count0"] = pts.get_num_points_inspected()
        if weighted:
            run["priority"] = np.asarray(pts.priority_vector, np.float64).tolist()
        acts, states, obs, rew, term, trunc, count, weight = [], [], [], [], [], [], [], []
        status = "Running"
        for _ in range(steps):
            a = (scale * rng.uniform(-1.0, 1.0, 3)).astype(np.float32)
            o, r, te, tr, info = env.step(a)
            acts.append(a.tolist())
            states.append(env.deputy.state.tolist())
            obs.append(np.asarray(o, np.float64).tolist())
            rew.append(float(r))
            term.append(bool(te))
            trunc.append(bool(tr))
            count.append(pts.get_num_points_inspected())
            weight.append(float(pts.get_total_weight_inspected()))
            status = info["status"]
            if te or tr:
                break
        run.update(actions=acts, states=states, obs=obs, reward=rew, terminated=term)
        run.update(truncated=trunc, count=count, weight=weight)
        run["status"] = status if (term[-1] or trunc[-1]) else "Running"
        runs.append(run)
    versions = {
        k: importlib.metadata.version(k)
        for k in ("safe-autonomy-sims", "safe-autonomy-simulation", "scikit-learn", "numpy")
    }
    return {"versions": versions, "python": sys.version.split()[0], "runs": runs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "which",
        choices=[
            "docking-env",
            "multidocking-env",
            "rta-filter",
            "docking-trace",
            "multidocking-trace",
            "inspection-trace",
            "inspection-env",
        ],
    )
    ap.add_argument("--weighted", action="store_true", help="inspection: the weighted task")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--action-scale", type=float, default=1.0)
    ap.add_argument("--near", action="store_true", help="start 1-4 m out, closing")
    ap.add_argument("--agents", type=int, default=2, help="multidocking-trace: deputies")
    a = ap.parse_args(argv)
    if a.which == "docking-trace":
        print(json.dumps(docking_trace(a.seeds, a.steps, a.action_scale, a.near)))
        return 0
    if a.which == "inspection-trace":
        out = inspection_trace(a.seeds, a.steps, a.action_scale, a.near, a.weighted)
        print(json.dumps(out))
        return 0
    if a.which == "inspection-env":
        print(json.dumps(inspection_env(a.seconds, a.repeats, a.weighted)))
        return 0
    if a.which == "multidocking-trace":
        out = multidocking_trace(a.seeds, a.steps, a.action_scale, a.near, a.agents)
        print(json.dumps(out))
        return 0
    fn = {"docking-env": docking_env, "multidocking-env": multidocking_env}.get(a.which, rta_filter)
    print(json.dumps(fn(a.seconds, a.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
