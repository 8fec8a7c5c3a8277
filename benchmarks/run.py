"""One table of jaxsat's throughput, optionally side by side with the tools people would use.

    python benchmarks/run.py                 # jaxsat only
    python benchmarks/run.py --peers         # + safe-autonomy-sims and run-time-assurance
    python benchmarks/run.py --quick         # smaller sizes, no training row

Rows (medians of --repeats timed runs after a warm-up/compile run, unless said otherwise):
- env steps/s: WaypointEnv, jit(scan(vmap(step))) with fresh auto-reset, uniform random
  actions (as the peer's) and a 64x64 MLP policy, N envs split over every device
  (benchmarks/env_throughput.py, in a fresh process with x64 off as training runs);
- RTA filter solves/s: RTAFilter on random two-deputy states (each solve: both QP passes of one
  deputy), float64, jit(vmap);
- SIM (J2) and CPS plant agent-seconds/s: 1 s control periods of N single-agent runs from
  distinct random starts under a bounded feedback law (as benchmarks/cps_throughput.py, whose
  runs all share one start: deterministic identical runs that vmap computes only once);
- training env steps/s: brax PPO `train.py --preset paper` steady-state steps/s, fresh process
  (benchmarks/train_throughput.py; skipped by --quick or --no-training);
- sweep scenario runs/min: an Exp-3-style sweep (SIM plant, RTA on, timing jitter, r_c and
  waypoint-scale factors) in process: cold (compile included) and warm.

--peers installs each peer into its own virtual environment under .benchvenvs/ (once; reused
after) and times it with benchmarks/peer_bench.py in a subprocess, in the same run:
- safe-autonomy-sims 4.2.3 gymnasium Docking-v0 (needs Python 3.10; the light install:
  safe-autonomy-simulation 2.2.1, run-time-assurance 1.18.5, gymnasium, pettingzoo, then
  safe-autonomy-sims 4.2.3 without its dependencies (the full install pulls ray, tensorflow
  and torch, ~8 GB));
- run-time-assurance 1.18.5 Docking3dExplicitOptimizationRTA.filter_control.
A peer that cannot be installed (no Python 3.10, no network) is reported as such.
The machine may be shared: all rates are lower bounds; ratios are measured in one run.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxsat import compile_cache  # noqa: E402  (imports no jax)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
VENVS = ROOT / ".benchvenvs"
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")
sys.path.insert(0, str(HERE))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsat  # noqa: E402

PEERS = {
    "sas": {
        "python": "3.10",
        "install": [
            [
                "safe-autonomy-simulation==2.2.1",
                "run-time-assurance==1.18.5",
                "gymnasium",
                "pettingzoo",
            ],
            ["--no-deps", "safe-autonomy-sims==4.2.3"],
        ],
        "bench": "docking-env",
    },
    "rta": {
        "python": None,  # any Python 3.8+; the current interpreter
        "install": [["run-time-assurance==1.18.5"]],
        "bench": "rta-filter",
    },
}


def _median_time(fn, repeats: int) -> float:
    fn(0)
    ts = []
    for r in range(repeats):
        t0 = time.perf_counter()
        fn(r + 1)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


# --- jaxsat rows ---------------------------------------------------------------
def bench_env(n: int, steps: int, repeats: int, policy: str = "mlp") -> float:
    """env_throughput's jax runner in a fresh process with x64 off (training runs float32)."""
    code = (
        f"import json, sys; sys.path.insert(0, {str(HERE)!r})\n"
        "from env_throughput import make_jax_runner, median_rate\n"
        f"print(json.dumps(median_rate(make_jax_runner({n}, {steps}, {policy!r}), {n}, {steps}, "
        f"{repeats})))\n"
    )
    env = dict(os.environ, JAX_ENABLE_X64="0")
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    if p.returncode:
        raise RuntimeError(f"env benchmark failed: {p.stderr[-500:]}")
    return float(p.stdout.strip().splitlines()[-1])


def bench_rta(n: int, repeats: int) -> float:
    """Deputy filter solves/s: n two-deputy filter calls per timed run."""
    from jaxsat.constants import N_DEFAULT
    from jaxsat.rta import RTAFilter
    from jaxsat.sharding import batch_mesh, shard_batch

    filt = RTAFilter()
    A = 2
    f = jax.jit(jax.vmap(lambda rel, acc, nom: filt(rel, acc, nom, N_DEFAULT)[0]))
    mesh = batch_mesh()
    n = -(-n // mesh.size) * mesh.size

    def go(seed):
        rng = np.random.default_rng(seed)
        rel = np.concatenate(
            [rng.uniform(-300, 300, (n, A, 3)), rng.uniform(-4, 4, (n, A, 3))], axis=-1
        )
        acc = rng.uniform(-0.5, 0.5, (n, A, 3))
        nom = rng.uniform(-1, 1, (n, A, 3))
        args = [shard_batch(x, mesh) for x in (rel, acc, nom)]
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        return time.perf_counter() - t0

    go(0)
    return n * A / statistics.median([go(r + 1) for r in range(repeats)])


def bench_plant(kind: str, n: int, steps: int, repeats: int) -> float:
    """Agent-seconds/s of n single-agent runs, each from its own start (so that vmap really
    computes n runs: identical deterministic runs would be computed once)."""
    from jaxsat.plants import CPSPlant, J2Plant

    plant = J2Plant() if kind == "sim" else CPSPlant(inner=J2Plant())
    goal = jnp.array([300.0, 0.0, 0.0])

    @jax.jit
    def run(keys, starts):
        def episode(key, start):
            k0, k1 = jax.random.split(key)
            s = plant.init(jnp.concatenate([start, jnp.zeros(3)])[None], k0)

            def body(s, k):
                rel = plant.observe(s)
                u = jnp.clip(0.01 * (goal - rel[:, :3]) - 0.5 * rel[:, 3:], -1.0, 1.0)
                return plant.step(s, u, k), None

            s, _ = jax.lax.scan(body, s, jax.random.split(k1, steps))
            return plant.true_state(s).sum()

        return jax.vmap(episode)(keys, starts)

    def go(seed):
        rng = np.random.default_rng(seed)
        starts = jnp.asarray(rng.uniform(-300.0, 300.0, (n, 3)))
        keys = jax.random.split(jax.random.PRNGKey(seed), n)
        jax.block_until_ready(run(keys, starts))

    return n * steps * plant.dt / _median_time(go, repeats)


def bench_training(timesteps: int) -> dict:
    from train_throughput import ROOT, run_one

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        return run_one(ROOT, 0, out, None, jax.device_count(), timesteps=timesteps, stop=False)


def bench_sweep(runs: int, repeats: int) -> dict:
    from sweep_scale import measure_sweep

    from jaxsat.sweep import SweepDesign

    d = SweepDesign.from_dict(
        {
            "name": "bench-exp3",
            "scenario": "exp3",
            "replicates": max(1, runs // 6),
            "factors": {
                "plant": ["sim"],
                "rta": [True],
                "jitter": [0.1],
                "r_c": [45.0, 55.0],
                "waypoint_scale": [0.9, 1.0, 1.1],
            },
        }
    )
    return measure_sweep(d, jaxsat.load_policy(), repeats=repeats)


# --- peers ---------------------------------------------------------------
def _find_python(version: str | None) -> str | None:
    if version is None:
        return sys.executable
    cands = [shutil.which(f"python{version}")]
    cands += sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{version}*/bin/python")))
    cands += sorted(glob.glob(f"/root/.pyenv/versions/{version}*/bin/python"))
    for c in cands:
        if not c:
            continue
        try:
            out = subprocess.run([c, "--version"], capture_output=True, text=True, timeout=20)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if out.returncode == 0 and out.stdout.split()[-1].startswith(version + "."):
            return c
    return None


def ensure_peer(name: str, log) -> tuple[Path | None, str]:
    """The peer's venv python (installing it once), or (None, reason)."""
    spec = PEERS[name]
    venv = VENVS / name
    py = venv / "bin" / "python"
    stamp = venv / ".installed"
    if stamp.is_file():
        return py, "ok"
    base = _find_python(spec["python"])
    if base is None:
        return None, f"not measured: no Python {spec['python']} found"
    log(f"installing peer {name!r} into {venv} (one time) ...")
    try:
        subprocess.run(
            [base, "-m", "venv", "--clear", str(venv)], check=True, capture_output=True, text=True
        )
        for args in spec["install"]:
            subprocess.run(
                [str(py), "-m", "pip", "install", "-q", *args],
                check=True,
                capture_output=True,
                text=True,
            )
    except subprocess.CalledProcessError as e:
        tail = (e.stderr or "").strip().splitlines()[-1:] or ["?"]
        return None, f"not measured: install failed ({tail[0][:120]})"
    stamp.write_text("\n".join(" ".join(a) for a in spec["install"]) + "\n")
    return py, "ok"


def bench_peer(name: str, seconds: float, repeats: int, log) -> dict:
    py, status = ensure_peer(name, log)
    if py is None:
        return {"status": status}
    cmd = [
        str(py),
        str(HERE / "peer_bench.py"),
        PEERS[name]["bench"],
        "--seconds",
        str(seconds),
        "--repeats",
        str(repeats),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode:
        return {"status": f"not measured: run failed ({p.stderr.strip()[-160:]})"}
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["status"] = "ok"
    return out


# --- table ---------------------------------------------------------------
def _fmt(x, unit=""):
    if x is None:
        return "-"
    return f"{x:,.0f}{unit}" if x >= 100 else f"{x:,.3g}{unit}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--peers", action="store_true", help="also measure the peer tools")
    ap.add_argument("--quick", action="store_true", help="small sizes, no training row")
    ap.add_argument("--no-training", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--env-envs", type=int, default=16384)
    ap.add_argument("--rta-batch", type=int, default=8192)
    ap.add_argument("--plant-runs", type=int, default=512)
    ap.add_argument("--sweep-runs", type=int, default=2048)
    ap.add_argument(
        "--train-timesteps",
        type=int,
        default=1_000_000,
        help="training budget for the steady steps/s (default 1e6; the paper preset's is 3e6)",
    )
    ap.add_argument("--peer-seconds", type=float, default=5.0)
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    compile_cache.add_option(ap)
    a = ap.parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    jax.config.update("jax_enable_x64", True)  # the RTA and the SIM plant are float64
    if a.quick:
        a.env_envs, a.rta_batch, a.plant_runs, a.sweep_runs = 4096, 2048, 128, 512
        a.no_training = True

    def log(s):
        print(s, file=sys.stderr, flush=True)

    res: dict = {}
    t_all = time.perf_counter()
    log("env ...")
    res["env_random_steps_per_s"] = bench_env(a.env_envs, 200, a.repeats, "random")
    res["env_steps_per_s"] = bench_env(a.env_envs, 200, a.repeats, "mlp")
    log("rta ...")
    res["rta_solves_per_s"] = bench_rta(a.rta_batch, a.repeats)
    log("plants ...")
    res["sim_agent_s_per_s"] = bench_plant("sim", a.plant_runs, 100, a.repeats)
    res["cps_agent_s_per_s"] = bench_plant("cps", a.plant_runs, 20, a.repeats)
    if not a.no_training:
        log("training (fresh train.py process) ...")
        try:
            tr = bench_training(a.train_timesteps)
            res["train_steps_per_s"] = tr["steady_sps"]
        except Exception as e:  # noqa: BLE001 - reported in the table
            res["train_steps_per_s"] = None
            res["train_error"] = str(e)[-200:]
    log("sweep ...")
    sw = bench_sweep(a.sweep_runs, max(1, a.repeats - 1))
    res["sweep_cold_runs_per_min"] = sw["cold_runs_per_min"]
    res["sweep_warm_runs_per_min"] = sw["warm_runs_per_min"]
    if a.peers:
        log("peer: safe-autonomy-sims ...")
        res["peer_sas"] = bench_peer("sas", a.peer_seconds, a.repeats, log)
        log("peer: run-time-assurance ...")
        res["peer_rta"] = bench_peer("rta", a.peer_seconds, a.repeats, log)

    dev = f"{jax.device_count()} {jax.devices()[0].platform} device(s), {os.cpu_count()} CPUs"
    print(
        f"jaxsat {jaxsat.__version__}, jax {jax.__version__}, {dev}; "
        f"median of {a.repeats}; {time.perf_counter() - t_all:.0f} s in all\n"
    )
    rows = [
        (
            "env steps/s, random actions",
            res["env_random_steps_per_s"],
            f"WaypointEnv, {a.env_envs} envs",
            res.get("peer_sas"),
        ),
        ("env steps/s, MLP policy", res["env_steps_per_s"], "same, 64x64 tanh MLP", None),
        (
            "RTA filter solves/s",
            res["rta_solves_per_s"],
            f"RTAFilter, {a.rta_batch} x 2 deputies, 2 QP passes",
            res.get("peer_rta"),
        ),
        (
            "SIM (J2) plant agent-s/s",
            res["sim_agent_s_per_s"],
            f"{a.plant_runs} runs x 100 s",
            None,
        ),
        ("CPS plant agent-s/s", res["cps_agent_s_per_s"], f"{a.plant_runs} runs x 20 s", None),
        (
            "training env steps/s",
            res.get("train_steps_per_s"),
            "train.py --preset paper, steady" if not a.no_training else "skipped",
            None,
        ),
        (
            "sweep runs/min, cold",
            res["sweep_cold_runs_per_min"],
            f"Exp-3-style, SIM + RTA, {sw['runs']} runs, compile included",
            None,
        ),
        ("sweep runs/min, warm", res["sweep_warm_runs_per_min"], "same, compiled", None),
    ]
    hdr = "| quantity | jaxsat | setting | peer | peer rate | jaxsat / peer |"
    print(hdr)
    print("|---|---|---|---|---|---|")
    for name, val, setting, peer in rows:
        if peer is None:
            pcol = prate = ratio = "" if not a.peers else "-"
        elif peer.get("status") != "ok":
            pcol, prate, ratio = peer["status"], "-", "-"
        else:
            pcol = f"{peer['tool']} ({peer['what']}, Python {peer['python']})"
            prate = _fmt(peer["rate"])
            ratio = f"{val / peer['rate']:,.0f}x" if val else "-"
        print(f"| {name} | {_fmt(val)} | {setting} | {pcol} | {prate} | {ratio} |")
    if a.json:
        a.json.write_text(json.dumps(res, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
