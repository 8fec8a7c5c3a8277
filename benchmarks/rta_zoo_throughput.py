"""RTA zoo filter calls per CPU-second: jaxsat batched vs run-time-assurance 1.18.6 one state
per call, each kind, in one run.

    PYTHONPATH=. python benchmarks/rta_zoo_throughput.py            # table to stdout
    PYTHONPATH=. python benchmarks/rta_zoo_throughput.py --batch 10000 --peer-states 2000

jaxsat: jit(vmap) of the filter on --batch random docking states (benchmarks/rta_parity.py's
distribution), compiled first, then --repeats timed calls; the rate is batch / median process
CPU seconds of one call (all threads of the process count). The peer: its ``filter_control`` on
--peer-states of the same states (inspection1v1: its own distribution) in a subprocess from
.benchvenvs/rta-parity (float64, as the parity run; the implicit ASIF with its jit of the
trajectory off, as it fails otherwise), rate = states / CPU seconds of the loop. CPU model
and load are printed with the table.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rta_parity import PEER_FILTERS, _cpu, ensure_peer, run_peer, states_for  # noqa: E402

from jaxsat.rta import zoo  # noqa: E402

jax.config.update("jax_enable_x64", True)

PEER_STATES = {"docking3d-implicit-switching": 500, "docking3d-implicit-optimization": 300}


def jaxsat_rate(name: str, batch: int, repeats: int, seed: int) -> float:
    filt = zoo.make(name)
    x, u = states_for(name, filt, np.random.default_rng(seed), batch)
    x, u = jax.device_put(x), jax.device_put(u)
    jax.block_until_ready(filt(x, u, 1.0))
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        jax.block_until_ready(filt(x, u, 1.0))
        ts.append(time.process_time() - t0)
    return batch / statistics.median(ts)


def peer_rate(py, name: str, n: int, seed: int) -> float:
    x, u = states_for(name, zoo.make(name), np.random.default_rng(seed), n)
    out = run_peer(py, "random", {"name": name, "states": x, "u_des": u, "step_size": 1.0}, True)
    return n / float(out["cpu_s"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--peer-states", type=int, default=2000)
    ap.add_argument("--filters", nargs="*", default=PEER_FILTERS)
    ap.add_argument("--out", default="results/rta_zoo_throughput.json")
    a = ap.parse_args(argv)
    py = ensure_peer()
    rows = {}
    for i, name in enumerate(a.filters):
        j = jaxsat_rate(name, a.batch, a.repeats, i)
        p = peer_rate(py, name, min(a.peer_states, PEER_STATES.get(name, a.peer_states)), i)
        rows[name] = {"jaxsat": j, "peer": p, "ratio": j / p}
        print(json.dumps({name: rows[name]}), file=sys.stderr, flush=True)
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "load_after": os.getloadavg(),
        "batch": a.batch,
        "rows": rows,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(f"CPU {res['cpu']} ({res['cores']} cores), load {res['load_after']}, {res['date']}")
    print("| filter | jaxsat calls/CPU-s (batch) | peer calls/CPU-s | ratio |")
    print("|---|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {r['jaxsat']:,.0f} | {r['peer']:,.0f} | {r['ratio']:,.0f}x |")


if __name__ == "__main__":
    main()
