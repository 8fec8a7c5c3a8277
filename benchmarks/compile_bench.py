"""Compile cost of the entry points: programs compiled, compile time, and what the persistent
compilation cache (``jaxsat.compile_cache``) saves on a second run.

    python benchmarks/compile_bench.py                 # evaluate.py x3 + the Exp-3 sweep x2
    python benchmarks/compile_bench.py --skip-evaluate --json out.json

Every row is a fresh process with its own cache folder (a temporary root, so the user's cache
is neither used nor touched):

- ``python evaluate.py`` three times: --no-cache, then with an empty cache (the first run on a
  machine: it compiles and writes the cache), then again (the second run: it loads). Per run:
  wall time, programs (XLA compile requests: compiled, or loaded from the cache), seconds in
  XLA compile or cache load, in tracing (nested traces counted in their parents too) and in
  lowering, and cache hits and misses.
- the Exp-3 SIM+RTA sweep of ``benchmarks/run.py`` (``measure_sweep``) twice: with an empty
  cache and again; each reports cold runs/min (the first sweep of the process, compile or
  cache load included) and warm runs/min (the same sweep again in the process).

The machine may be shared: every ratio here is of runs made one after the other in one
invocation; give the CPU and the load with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EVENTS = {
    "/jax/core/compile/backend_compile_duration": "compile_or_load_s",
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
}


def _child(argv: list[str]) -> int:
    """Run one entry point in this process with JAX's compile events counted."""
    import jax

    stats = {"programs": 0, "cache_hits": 0, "cache_misses": 0, **{v: 0.0 for v in EVENTS.values()}}

    def on_duration(event, secs, **kw):
        if event in EVENTS:
            stats[EVENTS[event]] += secs
            if event.endswith("backend_compile_duration"):
                stats["programs"] += 1

    def on_event(event, **kw):
        if event == "/jax/compilation_cache/cache_hits":
            stats["cache_hits"] += 1
        elif event == "/jax/compilation_cache/cache_misses":
            stats["cache_misses"] += 1

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    jax.monitoring.register_event_listener(on_event)
    what, args = argv[0], argv[1:]
    t0 = time.perf_counter()
    if what == "evaluate":
        from jaxsat.cli.evaluate import main

        rc = main(args)
    elif what == "sweep":
        sys.path.insert(0, str(HERE))
        from run import bench_sweep

        from jaxsat import compile_cache

        jax.config.update("jax_enable_x64", True)
        compile_cache.configure()
        stats.update(bench_sweep(int(args[0]), int(args[1])))
        rc = 0
    else:
        raise SystemExit(f"compile_bench: unknown child {what!r}")
    stats["wall_s"] = time.perf_counter() - t0
    stats["rc"] = rc
    Path(os.environ["COMPILE_BENCH_OUT"]).write_text(json.dumps(stats))
    return 0


def _run(what: list[str], cache_root: Path, tmp: Path) -> dict:
    out = tmp / f"stats-{time.monotonic_ns()}.json"
    env = {**os.environ, "JAXSAT_CACHE_DIR": str(cache_root), "COMPILE_BENCH_OUT": str(out)}
    if what[0] == "sweep":  # as benchmarks/run.py: every core a device
        env.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", *what],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if p.returncode or not out.exists():
        raise RuntimeError(f"{' '.join(what)} failed:\n{p.stderr[-3000:]}")
    stats = json.loads(out.read_text())
    stats["process_wall_s"] = wall
    return stats


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return _child(argv[1:])
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--skip-evaluate", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--sweep-runs", type=int, default=2048)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    from jaxsat.compile_cache import cpu_description  # imports no jax

    res: dict = {
        "cpu": cpu_description()["model"],
        "cores": os.cpu_count(),
        "load_before": os.getloadavg()[0],
    }
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        if not a.skip_evaluate:
            ev_fig = ["evaluate", "--out", str(tmp / "ev"), "--overwrite"]
            for name, cmd, root in (
                ("evaluate_no_cache", [*ev_fig, "--no-cache"], tmp / "unused"),
                ("evaluate_first", ev_fig, tmp / "ev-cache"),
                ("evaluate_second", ev_fig, tmp / "ev-cache"),
            ):
                print(f"{name} ...", file=sys.stderr, flush=True)
                res[name] = _run(cmd, root, tmp)
            res["evaluate_second_over_first"] = (
                res["evaluate_second"]["process_wall_s"] / res["evaluate_first"]["process_wall_s"]
            )
            res["evaluate_second_over_no_cache"] = (
                res["evaluate_second"]["process_wall_s"]
                / res["evaluate_no_cache"]["process_wall_s"]
            )
        if not a.skip_sweep:
            for name in ("sweep_first", "sweep_second"):
                print(f"{name} ...", file=sys.stderr, flush=True)
                res[name] = _run(["sweep", str(a.sweep_runs), "2"], tmp / "sw-cache", tmp)
            s = res["sweep_second"]
            res["sweep_cold_over_warm_cached"] = s["cold_runs_per_min"] / s["warm_runs_per_min"]
            f = res["sweep_first"]
            res["sweep_cold_over_warm_empty_cache"] = (
                f["cold_runs_per_min"] / f["warm_runs_per_min"]
            )
    res["load_after"] = os.getloadavg()[0]
    text = json.dumps(res, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
