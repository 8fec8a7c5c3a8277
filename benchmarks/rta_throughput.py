"""RTA QP throughput: jaxsat's exact relaxed-QP solver vmapped vs a quadprog loop, same instances.

    python benchmarks/rta_throughput.py [--sizes 1 1024 65536] [--repeats 5] [--ref 2000]
    python benchmarks/rta_throughput.py --standoff 1000      # closed-loop Exp-2 figures too
    python benchmarks/rta_throughput.py --sizes --liveness 1000   # roundabout-bias sweep only

Instances: benchmarks/harness/rta_instances.py (1-3 neighbours plus the chief, separations
30-400 m, speeds 0-8 m/s, gamma3 1e2..1e8, ~11% hard-infeasible), float64. jaxsat solves the
filter's form (4 collision rows, speed, acceleration, discrete-speed rows + the thrust box in
closed form) with the default fixed iteration count, and with early exit; the reference is
quadprog (Goldfarb-Idnani, compiled) on the explicit-slack QP with the box as six rows, one
instance per call in a Python loop. Reported: median QPs/s over repeats after a warm-up call,
the ratio to the reference and the max |u - u_ref| over the reference instances.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: benchmarks.harness

# One XLA host device per core: the vmapped batch is split across them (jaxsat.sharding).
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.harness.rta_instances import quadprog_reference, random_instances  # noqa: E402
from jaxsat.rta import solve_relaxed_qp  # noqa: E402
from jaxsat.rta.qp import DEFAULT_ITERS  # noqa: E402
from jaxsat.sharding import batch_mesh, batch_sharding  # noqa: E402


def _time(f, args, repeats):
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def qp_table(sizes, repeats, n_ref, seed=0):
    n_max = max(max(sizes), n_ref)
    d = random_instances(n_max, seed=seed)
    G, h, a, g = (jnp.asarray(d[k]) for k in ("G", "h", "u_nom", "gamma"))
    solvers = {
        f"jaxsat fixed ({DEFAULT_ITERS} it)": jax.jit(
            jax.vmap(lambda *x: solve_relaxed_qp(*x, box=1.0))
        ),
        "jaxsat early exit": jax.jit(
            jax.vmap(lambda *x: solve_relaxed_qp(*x, box=1.0, early_exit=True))
        ),
    }
    rows = []
    t0 = time.perf_counter()
    ref = np.stack(
        [
            quadprog_reference(d["G_box"][i], d["h_box"][i], d["u_nom"][i], d["gamma"][i])
            for i in range(n_ref)
        ]
    )
    t_ref = time.perf_counter() - t0
    ref_rate = n_ref / t_ref
    rows.append(("quadprog loop (explicit slack)", n_ref, ref_rate, 1.0, 0.0))
    for name, f in solvers.items():
        u_ref = np.asarray(f(G[:n_ref], h[:n_ref], a[:n_ref], g[:n_ref]))
        err = float(np.abs(u_ref - ref).max())
        for n in sizes:
            args = (G[:n], h[:n], a[:n], g[:n])
            if n % jax.device_count() == 0:
                sh = batch_sharding(batch_mesh())
                args = tuple(jax.device_put(x, sh) for x in args)
            t = _time(f, args, repeats)
            rows.append((name, n, n / t, (n / t) / ref_rate, err))
    print(f"devices: {jax.device_count()} x {jax.devices()[0].platform} (batch split across them)")
    print(f"{'solver':34s} {'batch':>7s} {'QPs/s':>12s} {'x quadprog':>11s} {'max|u-u_ref|':>13s}")
    for name, n, rate, ratio, err in rows:
        print(f"{name:34s} {n:7d} {rate:12.0f} {ratio:11.1f} {err:13.2e}")
    return rows


def standoff_table(n_runs, T=1000, delta=10.0, seed=11):
    """SPEC Exp-2 standoff on the CW plant with WaypointPD (same loop as the tests)."""
    from benchmarks.harness.standoff import make_standoff, perturbed
    from jaxsat.controllers import WaypointPD
    from jaxsat.rta import RTAFilter, RTAParams

    s, w = perturbed(n_runs, seed=seed, delta=delta)
    print(f"\nExp-2 standoff, {n_runs} runs, starts/waypoints +-{delta} m, {T} s, CW dt = 1 s")
    print(
        f"{'k_v':>4s} {'filter':8s} {'min sep agent':>13s} {'min sep chief':>13s} "
        f"{'max speed':>9s} {'all 8 reached':>13s} {'wall s':>7s}"
    )
    for kv in (1.0, 2.0):
        ctrl = WaypointPD(k_v=kv)
        for name, filt in (
            ("off", None),
            ("default", RTAFilter()),
            ("pure", RTAFilter(RTAParams.pure())),
        ):
            t0 = time.perf_counter()
            c = jax.device_get(make_standoff(filt, ctrl, T)(s, w))
            wall = time.perf_counter() - t0
            live = ((c["reached"] == 4).all(1) & (c["timeouts"] == 0).all(1)).mean()
            print(
                f"{kv:4.1f} {name:8s} {c['sep_aa'].min():13.2f} {c['sep_c'].min():13.2f} "
                f"{c['vmax'].max():9.3f} {live:13.3f} {wall:7.1f}"
            )


def liveness_table(n_runs, betas, kvs, T=2000, delta=10.0, seed=11):
    """Roundabout bias beta x velocity gain k_v on the perturbed standoff (default options else).

    live: all 8 waypoints reached, no 500 s timeout, within T s; timeout: some waypoint task
    timed out; flying: neither, still under way at T. t_done: mean / max over live runs of the
    time the later deputy finished; "off" rows (no filter) give the reference time; over: runs
    with a separation below r_c - 0.5 m or a speed above v_c + 0.05 m/s at some step.
    """
    from benchmarks.harness.standoff import make_standoff, perturbed
    from jaxsat.controllers import WaypointPD
    from jaxsat.rta import RTAFilter, RTAParams

    P = RTAParams()
    s, w = perturbed(n_runs, seed=seed, delta=delta)
    print(
        f"\nLiveness sweep, {n_runs} runs (seed {seed}), starts/waypoints +-{delta} m, {T} s, "
        "CW dt = 1 s"
    )
    print(
        f"{'k_v':>4s} {'beta N':>6s} {'live':>6s} {'timeout':>7s} {'flying':>6s} "
        f"{'sep agent':>9s} {'sep chief':>9s} {'max speed':>9s} {'t_done mean':>11s} "
        f"{'t_done max':>10s} {'over':>4s} {'max res':>8s} {'wall s':>6s}"
    )
    rows = []
    for kv in kvs:
        ctrl = WaypointPD(k_v=kv)
        for beta in [None, *betas]:
            filt = None if beta is None else RTAFilter(RTAParams(beta=beta))
            t0 = time.perf_counter()
            c = jax.device_get(make_standoff(filt, ctrl, T)(s, w))
            wall = time.perf_counter() - t0
            done = (c["reached"] == 4).all(1) & (c["timeouts"] == 0).all(1)
            tout = (c["timeouts"] > 0).any(1)
            flying = ~done & ~tout
            t_done = c["t_done"].max(1)[done]
            r = dict(
                k_v=kv,
                beta=beta,
                live=done.mean(),
                timeout=tout.mean(),
                flying=flying.mean(),
                sep_aa=c["sep_aa"].min(),
                sep_c=c["sep_c"].min(),
                vmax=c["vmax"].max(),
                t_mean=t_done.mean() if t_done.size else np.nan,
                t_max=t_done.max() if t_done.size else np.nan,
                res=float(np.max(c["res"])),
                fault=bool(np.any(c["fault"])),
                over=int(
                    np.sum(
                        (np.minimum(c["sep_aa"], c["sep_c"]) < P.r_c - 0.5)
                        | (c["vmax"] > P.v_c + 0.05)
                    )
                ),
            )
            rows.append(r)
            name = "off" if beta is None else f"{beta:.2f}"
            print(
                f"{kv:4.1f} {name:>6s} {r['live']:6.3f} {r['timeout']:7.3f} {r['flying']:6.3f} "
                f"{r['sep_aa']:9.2f} {r['sep_c']:9.2f} {r['vmax']:9.3f} {r['t_mean']:11.1f} "
                f"{r['t_max']:10.0f} {r['over'] if beta else '':>4} {r['res']:8.1e} {wall:6.1f}"
                + ("  FAULT" if r["fault"] else "")
            )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 1024, 4096, 16384, 65536])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ref", type=int, default=2000, help="instances solved by quadprog")
    ap.add_argument("--standoff", type=int, default=0, help="closed-loop runs (0: skip)")
    ap.add_argument("--liveness", type=int, default=0, help="bias-sweep runs (0: skip)")
    ap.add_argument("--betas", type=float, nargs="+", default=[0.5, 0.75, 1.0])
    ap.add_argument("--kvs", type=float, nargs="+", default=[1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--horizon", type=int, default=2000, help="liveness sweep horizon, s")
    ap.add_argument("--seed", type=int, default=11, help="liveness sweep perturbation seed")
    compile_cache.add_option(ap)
    args = ap.parse_args(argv)
    compile_cache.configure(enabled=not args.no_cache)
    jax.config.update("jax_enable_x64", True)  # the RTA quadratic program is float64
    print(
        f"jax {jax.__version__}, backend {jax.default_backend()}, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}"
    )
    if args.sizes:
        qp_table(args.sizes, args.repeats, args.ref)
    if args.standoff:
        standoff_table(args.standoff)
    if args.liveness:
        liveness_table(args.liveness, args.betas, args.kvs, T=args.horizon, seed=args.seed)


if __name__ == "__main__":
    main()
