"""Time to 99.5% eval success of `python train.py --preset fast`, cold and warm, side by side with
a reference commit's `python train.py` (its default recipe) in the same run.

Every run is a fresh `train.py --seed S --final-episodes 0` process (XLA host devices as in
`--devices`). "cold": an empty persistent compilation cache (a user's first run on a new
machine: every program is compiled, and written to the cache); "warm": the same recipe and seed
again on the cache the cold run left. The benchmark watches the run's metrics.jsonl and stops
the process at the first eval with success >= 99.5% (brax's evaluation: fresh episodes,
deterministic policy, as many as the recipe's num_eval_envs, printed in the summary); the
time is taken from the process start, Python imports and every compile included. A run that
never gets there is reported as such, with the recipe's last eval.

With --ref COMMIT (default 495300f) the same measurement runs on that commit, checked out into
a temporary git worktree, alternating with this tree's runs (per seed: this cold, ref cold,
this warm, ref warm) so that the machine's load hits both alike; the summary gives medians
over the seeds and the ratio this/ref. The machine may be shared: absolute seconds are upper
bounds on what it can do; the CPU model and the load at start and end are printed with them.

Expected duration: about 5 min on an idle 2-core machine with the defaults (3 seeds, both
caches, the reference; the reference's runs are the long ones, ~35 s cold each); about 2-3x
that under a load of 3-6.

Usage: python benchmarks/train_throughput.py [--seeds 0 1 2] [--cache off|warm|both]
       [--ref COMMIT | --ref none] [--preset fast] [--devices 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 0.995  # eval success
REF_DEFAULT = "495300f"


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        return "?"
    for ln in out.splitlines():
        if ln.startswith("Model name:"):
            return ln.split(":", 1)[1].strip()
    return "?"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]  # complete lines only
    return [json.loads(ln) for ln in lines if ln.strip()]


def run_one(
    tree: Path,
    seed: int,
    out: Path,
    cache: Path | None,
    devices: int,
    preset: str | None = None,
    timesteps: int | None = None,
    stop: bool = True,
) -> dict:
    """One train.py process in ``tree`` (cache None: disabled), stopped at the first eval
    >= TARGET unless ``stop`` is False."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["JAXSAT_CACHE_DIR"] = "" if cache is None else str(cache)
    env.pop("PYTHONPATH", None)
    cmd = [sys.executable, "train.py", "--seed", str(seed), "--out", str(out)]
    cmd += ["--final-episodes", "0"]
    if preset:
        cmd += ["--preset", preset]
    if timesteps:
        cmd += ["--timesteps", str(timesteps)]
    metrics = out / "metrics.jsonl"
    err_path = out.with_name(out.name + ".stderr")
    t0 = time.monotonic()
    with err_path.open("w") as err_fh:
        p = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=err_fh)
    reach, reach_t, first_t = None, None, None
    seen = 0
    while True:
        done = p.poll() is not None
        recs = _records(metrics)
        now = time.monotonic() - t0
        if len(recs) > seen:
            if seen == 0:
                first_t = now
            seen = len(recs)
            reach = reach or next((r for r in recs if r["eval_success"] >= TARGET), None)
            if reach is not None and reach_t is None:
                reach_t = now
                if stop:
                    break
        if done:
            break
        time.sleep(0.05)
    if p.poll() is None:
        p.terminate()
    p.wait()
    if reach is None and p.returncode:
        raise RuntimeError(f"train.py failed in {tree}:\n{err_path.read_text()[-2000:]}")
    recs = _records(metrics)
    sps = [r["sps"] for r in recs[2:] if r.get("sps") == r.get("sps")]
    run = json.loads((out / "run.json").read_text())
    ppo = run.get("config", run.get("ppo", {}))
    return {
        "seed": seed,
        "time_to_995_s": reach_t,
        "trainer_wall_at_995_s": reach["wall_s"] if reach else None,
        "step_to_995": reach["step"] if reach else None,
        "first_eval_s": first_t,
        "steady_sps": statistics.median(sps) if sps else None,
        "evals": len(recs),
        "last_success": recs[-1]["eval_success"] if recs else None,
        "eval_episodes": ppo.get("num_eval_envs"),
        "eval_interval": recs[1]["step"] - recs[0]["step"] if len(recs) > 1 else None,
    }


def _median(rows, key):
    v = [r[key] for r in rows if r[key] is not None]
    return statistics.median(v) if len(v) == len(rows) and v else None


def _fmt(v, nd=1):
    return "-" if v is None else f"{v:.{nd}f}"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument(
        "--cache",
        choices=("off", "warm", "both"),
        default="both",
        help="off: cold runs only; warm: warm only (primed by a cold run, not "
        "reported); both (default)",
    )
    ap.add_argument(
        "--ref",
        default=REF_DEFAULT,
        help=f"commit measured side by side (default {REF_DEFAULT}; none: skip)",
    )
    ap.add_argument(
        "--preset",
        default="fast",
        help="this tree's train.py --preset (default fast; the reference runs its default)",
    )
    ap.add_argument("--devices", type=int, default=2, help="XLA host devices (default 2)")
    ap.add_argument("--json", type=Path, default=None, help="write every run here")
    args = ap.parse_args()

    load0, t_start = _load(), time.monotonic()
    print(f"CPU: {_cpu_model()}, {os.cpu_count()} cores; load at start {load0}", flush=True)
    trees = {"this": ROOT}
    rows: dict[str, dict[str, list]] = {
        "this": {"cold": [], "warm": []},
        "ref": {"cold": [], "warm": []},
    }
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.ref != "none":
            wt = tmp / "ref"
            subprocess.run(
                ["git", "worktree", "add", "--detach", "-q", str(wt), args.ref],
                cwd=ROOT,
                check=True,
            )
            trees["ref"] = wt
        try:
            for s in args.seeds:
                caches = {k: tmp / f"cache-{k}-s{s}" for k in trees}
                for mode in ("cold", "warm"):
                    for k, tree in trees.items():
                        preset = args.preset if k == "this" else None
                        r = run_one(
                            tree, s, tmp / f"{k}-s{s}-{mode}", caches[k], args.devices, preset
                        )
                        r["load"] = _load()
                        if mode == "cold" and args.cache == "warm":
                            continue  # the priming run
                        if mode == "warm" and args.cache == "off":
                            continue
                        rows[k][mode].append(r)
                        print(json.dumps({"tree": k, "mode": mode, **r}), flush=True)
                    if args.cache == "off":
                        break
        finally:
            if "ref" in trees:
                subprocess.run(
                    ["git", "worktree", "remove", "--force", str(trees["ref"])],
                    cwd=ROOT,
                    check=False,
                )
    load1 = _load()
    ref_name = args.ref if "ref" in trees else None

    print(
        f"\nCPU: {_cpu_model()}, {os.cpu_count()} cores, {args.devices} XLA devices; load "
        f"(1/5/15 min) at start {load0}, at end {load1}; {time.monotonic() - t_start:.0f} s"
    )
    print(
        f"time to {100 * TARGET:.1f}% eval success, s from process start (compile included), "
        f"median of seeds {', '.join(map(str, args.seeds))}:"
    )
    hdr = f"{'':10} {'mode':5} {'median s':>9}  {'per seed s':<24} {'step at 99.5%':>14} "
    print(hdr + f"{'first eval s':>12} {'steady k sps':>12} {'eval episodes':>13}")
    for k in trees:
        for mode in ("cold", "warm"):
            rs = rows[k][mode]
            if not rs:
                continue
            name = f"this/{args.preset}" if k == "this" else f"{ref_name}"
            per = ", ".join(_fmt(r["time_to_995_s"]) for r in rs)
            steps = _median(rs, "step_to_995")
            sps = _median(rs, "steady_sps")
            print(
                f"{name:10} {mode:5} {_fmt(_median(rs, 'time_to_995_s')):>9}  {per:<24} "
                f"{'-' if steps is None else f'{steps:,.0f}':>14} "
                f"{_fmt(_median(rs, 'first_eval_s')):>12} "
                f"{_fmt(sps and sps / 1e3):>12} {rs[0]['eval_episodes']!s:>13}"
            )
    for mode in ("cold", "warm"):
        a, b = rows["this"][mode], rows["ref"][mode]
        if a and b:
            per = [
                x["time_to_995_s"] / y["time_to_995_s"]
                for x, y in zip(a, b)
                if x["time_to_995_s"] and y["time_to_995_s"]
            ]
            ma, mb = _median(a, "time_to_995_s"), _median(b, "time_to_995_s")
            ratio = ma / mb if ma and mb else None
            print(
                f"ratio this/{ref_name}, {mode}: {_fmt(ratio, 2)} (medians; per seed "
                f"{', '.join(f'{x:.2f}' for x in per)})"
            )
    cold, warm = _median(rows["this"]["cold"], "time_to_995_s"), None
    if rows["this"]["warm"]:
        warm = _median(rows["this"]["warm"], "time_to_995_s")
    checks = []
    if rows["this"]["cold"]:
        checks.append(("cold <= 15 s", cold is not None and cold <= 15.0))
        if rows["ref"]["cold"]:
            mb = _median(rows["ref"]["cold"], "time_to_995_s")
            checks.append(("cold <= 0.5x ref", bool(cold and mb and cold <= 0.5 * mb)))
    if rows["this"]["warm"]:
        checks.append(("warm <= 8 s", warm is not None and warm <= 8.0))
    print(
        "targets (this tree): "
        + "; ".join(f"{n}: {'met' if ok else 'not met'}" for n, ok in checks)
    )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "cpu": _cpu_model(),
                    "load_start": load0,
                    "load_end": load1,
                    "ref": ref_name,
                    "runs": rows,
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
