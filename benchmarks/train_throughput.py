"""Training throughput of `train.py --preset paper`: steps/s, compile time, time to 99.5%.

Each configuration runs train.py in a fresh process with the persistent compilation cache
disabled (cold compile, as a first run on a new machine), and with --cache both also with a
warm cache (a second run of the same recipe), then reads its metrics.jsonl:

- compile+first eval: wall time of the step-0 eval line (env reset, evaluator compile)
- first epoch: wall between the step-0 line and the first trained eval (includes the
  training compile); compile estimate = first epoch - median steady epoch
- steady steps/s: median of brax's training/sps over the epochs after the first
- time to >= 99.5% eval success (wall, compile included) and the step it happened at

It also times `train.py --preset smoke` (the pipeline check the tests run) over
--smoke-repeats fresh cold processes: median process wall and CPU seconds.

Usage: python benchmarks/train_throughput.py [--timesteps N] [--devices 2 1] [--seeds 0]
       [--smoke-repeats 3] [--cache off|both]
The machine may be shared: timings are lower bounds on what it can do; say so with them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_one(
    devices: int, seed: int, timesteps: int | None, out: Path, cache: Path | None = None
) -> dict:
    """One fresh train.py process; cache: the persistent compilation cache's root (None: off)."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["JAXSAT_CACHE_DIR"] = "" if cache is None else str(cache)
    cmd = [sys.executable, str(ROOT / "train.py"), "--preset", "paper", "--seed", str(seed)]
    cmd += ["--out", str(out), "--final-episodes", "0"]
    if timesteps:
        cmd += ["--timesteps", str(timesteps)]
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.time() - t0
    if p.returncode:
        raise RuntimeError(f"train.py failed:\n{p.stderr[-2000:]}")
    recs = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    steady = [r["training/sps"] for r in recs[2:] if "training/sps" in r]
    epoch_walls = [b["wall_s"] - a["wall_s"] for a, b in zip(recs[1:], recs[2:])]
    first_epoch = recs[1]["wall_s"] - recs[0]["wall_s"]
    reach = next((r for r in recs if r["eval_success"] >= 0.995), None)
    return {
        "devices": devices,
        "seed": seed,
        "cache": "off" if cache is None else "warm",
        "steps": recs[-1]["step"],
        "process_wall_s": wall,
        "train_wall_s": recs[-1]["wall_s"],
        "first_eval_s": recs[0]["wall_s"],
        "first_epoch_s": first_epoch,
        "compile_s_est": first_epoch - statistics.median(epoch_walls) if epoch_walls else None,
        "steady_sps": statistics.median(steady) if steady else None,
        "time_to_995_s": reach["wall_s"] if reach else None,
        "step_to_995": reach["step"] if reach else None,
        "final_eval_success": recs[-1]["eval_success"],
    }


def run_smoke(out: Path) -> dict:
    """One cold `train.py --preset smoke` process: wall and CPU seconds."""
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    env["JAXSAT_CACHE_DIR"] = ""
    cmd = [sys.executable, str(ROOT / "train.py"), "--preset", "smoke", "--out", str(out)]
    cmd += ["--final-episodes", "0"]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.time() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode:
        raise RuntimeError(f"train.py --preset smoke failed:\n{p.stderr[-2000:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    recs = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    return {"process_wall_s": wall, "cpu_s": cpu, "train_wall_s": recs[-1]["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timesteps", type=int, default=None, help="default: the preset's")
    ap.add_argument("--devices", type=int, nargs="+", default=[2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--smoke-repeats", type=int, default=3, help="0 skips the smoke timing")
    ap.add_argument(
        "--cache",
        choices=("off", "both"),
        default="off",
        help="off: every process compiles (a first run on a new machine); both: also each "
        "seed with a warm persistent compilation cache (primed by one extra run), the two "
        "alternating so that load hits them alike",
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = []
    smoke = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.smoke_repeats):
            smoke.append(run_smoke(Path(tmp) / f"smoke{i}"))
            print(json.dumps({"smoke": smoke[-1]}), flush=True)
        cache = Path(tmp) / "xla-cache"
        for d in args.devices:
            if args.cache == "both":  # prime the cache (not reported)
                run_one(d, args.seeds[0], args.timesteps, Path(tmp) / f"d{d}-prime", cache)
            for s in args.seeds:
                modes = [None] if args.cache == "off" else [None, cache]
                for c in modes:
                    tag = "off" if c is None else "warm"
                    rows.append(run_one(d, s, args.timesteps, Path(tmp) / f"d{d}-s{s}-{tag}", c))
                    print(json.dumps(rows[-1]), flush=True)

    def fmt(v, nd=1):
        return "-" if v is None else f"{v:.{nd}f}"

    hdr = (
        "devices",
        "seed",
        "cache",
        "steps",
        "steady k steps/s",
        "compile s (est)",
        "first eval s",
        "to 99.5% s",
        "step at 99.5%",
        "train wall s",
    )
    print("\n" + " | ".join(hdr))
    for r in rows:
        print(
            " | ".join(
                [
                    str(r["devices"]),
                    str(r["seed"]),
                    r["cache"],
                    f"{r['steps']:,}",
                    fmt(r["steady_sps"] and r["steady_sps"] / 1e3),
                    fmt(r["compile_s_est"]),
                    fmt(r["first_eval_s"]),
                    fmt(r["time_to_995_s"]),
                    f"{r['step_to_995']:,}" if r["step_to_995"] else "-",
                    fmt(r["train_wall_s"]),
                ]
            )
        )
    if args.cache == "both":
        for d in args.devices:
            pairs = [
                (a["time_to_995_s"], b["time_to_995_s"])
                for a, b in zip(rows[::2], rows[1::2])
                if a["devices"] == d and a["time_to_995_s"] and b["time_to_995_s"]
            ]
            if pairs:
                ratios = [b / a for a, b in pairs]
                print(
                    f"time to 99.5%, warm cache / no cache, {d} device(s): median "
                    f"{statistics.median(ratios):.2f} over {len(ratios)} seeds "
                    f"({', '.join(f'{x:.2f}' for x in ratios)})"
                )
    by_dev = {}
    for r in rows:
        if r["steady_sps"] and r["cache"] == "off":
            by_dev.setdefault(r["devices"], []).append(r["steady_sps"])
    if len(by_dev) > 1:
        base = min(by_dev)
        for d, v in sorted(by_dev.items()):
            ratio = statistics.median(v) / statistics.median(by_dev[base])
            print(f"steady steps/s ratio {d} vs {base} devices: {ratio:.2f}x")
    if smoke:
        med = {k: statistics.median(r[k] for r in smoke) for k in smoke[0]}
        print(
            f"\nsmoke preset, {len(smoke)} cold processes (median): process wall "
            f"{med['process_wall_s']:.1f} s, CPU {med['cpu_s']:.1f} s, training wall "
            f"{med['train_wall_s']:.1f} s (min/max process wall "
            f"{min(r['process_wall_s'] for r in smoke):.1f}/"
            f"{max(r['process_wall_s'] for r in smoke):.1f} s)"
        )
    if args.json:
        args.json.write_text(json.dumps({"paper": rows, "smoke": smoke}, indent=2))


if __name__ == "__main__":
    main()
