"""Peer tools, timed inside their own virtual environments (run by benchmarks/run.py --peers).

    .benchvenvs/sas/bin/python benchmarks/peer_bench.py docking-env [--seconds 5] [--repeats 3]
    .benchvenvs/rta/bin/python benchmarks/peer_bench.py rta-filter  [--seconds 5] [--repeats 3]

docking-env: safe-autonomy-sims' gymnasium ``Docking-v0`` (CW docking, one env), uniform random
actions, reset on episode end; env steps/s. rta-filter: run-time-assurance's
``Docking3dExplicitOptimizationRTA.filter_control`` on random docking states (positions within
1 km, speeds within 2 m/s) and random desired thrusts; filter calls/s (one deputy per call).
Each: a warm-up (its JIT compiles) and then the median over repeats of a timed window.
Prints one JSON line. Uses only the peer's own packages and numpy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np


def _measure(fn, seconds: float, repeats: int, tool: str, what: str) -> dict:
    """Warm fn up (5 calls), then its calls/s over `repeats` windows of `seconds` -> result row.

    fn() does a chunk of work and returns how many operations it did.
    """
    for _ in range(5):
        fn()
    rates = []
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while (el := time.perf_counter() - t0) < seconds:
            n += fn()
        rates.append(n / el)
    return {
        "tool": tool,
        "what": what,
        "rate": statistics.median(rates),
        "rates": rates,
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("which", choices=["docking-env", "rta-filter"])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    fn = docking_env if a.which == "docking-env" else rta_filter
    print(json.dumps(fn(a.seconds, a.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
