"""Sweep at scale: runs per minute, and a kill midway + resume that must equal an uninterrupted run.

    python benchmarks/sweep_scale.py [--design examples/sweep_exp3.toml] [--kill-at 0.5]

1. uninterrupted: ``evaluate.py sweep DESIGN --out A.parquet`` in a fresh process, timed
   (compile, process start and writing included: what a user waits for);
2. killed: the same into B.parquet, SIGKILL once about ``--kill-at`` of the runs are written,
   then the same command again (it resumes), timed;
3. checks: B holds every run id exactly once and equals A row for row, bit for bit.

``measure_sweep`` (used by benchmarks/run.py) times an in-process sweep cold and warm.
The machine may be shared: rates are lower bounds.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DESIGN = ROOT / "examples" / "sweep_exp3.toml"


def _rows_written(out: Path) -> int:
    import pyarrow.parquet as pq

    n = 0
    for f in out.glob("part-*.parquet"):
        try:
            n += pq.ParquetFile(f).metadata.num_rows
        except Exception:  # being renamed
            pass
    return n


def _cmd(design: Path, out: Path) -> list[str]:
    return [sys.executable, str(ROOT / "evaluate.py"), "sweep", str(design), "--out", str(out)]


def _env(devices: int) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["JAXSAT_CACHE_DIR"] = ""  # cold compiles, as on a new machine
    return env


def kill_and_resume(design: Path, workdir: Path, kill_at: float, devices: int) -> dict:
    from jaxsat.sweep import load_design, read_results

    d = load_design(design)
    total = d.n_runs
    a, b = workdir / "uninterrupted.parquet", workdir / "killed.parquet"
    t0 = time.perf_counter()
    subprocess.run(_cmd(design, a), check=True, env=_env(devices), capture_output=True, cwd=ROOT)
    t_a = time.perf_counter() - t0

    t0 = time.perf_counter()
    p = subprocess.Popen(
        _cmd(design, b),
        env=_env(devices),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )
    killed_at = None
    while p.poll() is None:
        n = _rows_written(b) if b.exists() else 0
        if n >= kill_at * total:
            p.send_signal(signal.SIGKILL)
            p.wait()
            killed_at = n
            break
        time.sleep(0.2)
    t_kill = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run(_cmd(design, b), check=True, env=_env(devices), capture_output=True, cwd=ROOT)
    t_resume = time.perf_counter() - t0

    ta, tb = read_results(a), read_results(b)
    ids = tb.column("run_id").to_pylist()
    return {
        "runs": total,
        "uninterrupted_s": t_a,
        "runs_per_min": 60 * total / t_a,
        "killed_after_rows": killed_at,
        "killed_after_s": t_kill,
        "resume_s": t_resume,
        "every_run_once": ids == list(range(total)),
        "equal_to_uninterrupted": ta.equals(tb),
    }


def measure_sweep(design, policy, repeats: int = 2) -> dict:
    """In-process: cold (compile included) and warm runs/min of a SweepDesign, in memory."""
    import statistics

    from jaxsat.sweep import plan, run_sweep

    t0 = time.perf_counter()
    run_sweep(design, policy, None, progress=False)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_sweep(design, policy, None, progress=False)
        warm.append(time.perf_counter() - t0)
    n = design.n_runs
    return {
        "runs": n,
        "programs": len(plan(design)),
        "cold_runs_per_min": 60 * n / cold,
        "warm_runs_per_min": 60 * n / statistics.median(warm),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--design", type=Path, default=DEFAULT_DESIGN)
    ap.add_argument("--kill-at", type=float, default=0.5, help="fraction of runs before SIGKILL")
    ap.add_argument("--devices", type=int, default=os.cpu_count())
    ap.add_argument("--workdir", type=Path, default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        wd = args.workdir or Path(tmp)
        wd.mkdir(parents=True, exist_ok=True)
        r = kill_and_resume(args.design, wd, args.kill_at, args.devices)
    print(
        f"design {args.design.name}: {r['runs']:,} runs, {args.devices} device(s), "
        f"{os.cpu_count()} CPUs"
    )
    print(
        f"  uninterrupted: {r['uninterrupted_s']:.1f} s = {r['runs_per_min']:,.0f} runs/min "
        "(fresh process, compile included)"
    )
    print(
        f"  killed (SIGKILL) after {r['killed_after_rows']:,} rows / "
        f"{r['killed_after_s']:.1f} s; resume took {r['resume_s']:.1f} s"
    )
    print(
        f"  every run exactly once: {r['every_run_once']}; "
        f"equal to uninterrupted: {r['equal_to_uninterrupted']}"
    )
    return 0 if (r["every_run_once"] and r["equal_to_uninterrupted"]) else 1


if __name__ == "__main__":
    sys.exit(main())
