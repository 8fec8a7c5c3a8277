"""One table of jaxsat's throughput, optionally side by side with the tools people would use.

    python benchmarks/run.py                 # jaxsat only
    python benchmarks/run.py --peers         # + safe-autonomy-sims and run-time-assurance
    python benchmarks/run.py --quick         # smaller sizes, no training row

Rows, each a median of --repeats timed runs after a warm-up (compile) run. A rate is per
second of wall time unless it says per CPU-second (time.process_time: every thread of the
process, so it does not depend on how many cores the run got); the two per CPU-second rows
are the README's numbers table's quantities under the same names:
- WaypointEnv steps per second: jit(scan(vmap(step))) with fresh auto-reset, uniform random
  actions or a 64x64 MLP choosing them, N envs split over every device
  (benchmarks/env_throughput.py, in a fresh process with x64 off as training runs);
- docking env steps per CPU-second: make("docking"), random actions, as
  benchmarks/docking_throughput.py; peer: safe-autonomy-sims Docking-v0, one env;
- RTA filter (RTAFilter) deputy solves per second: the paper's filter on random two-deputy
  states (a solve: both QP passes of one deputy), float64, jit(vmap);
- RTA zoo explicit ASIF calls per CPU-second: docking3d-explicit-optimization on a batch of
  states, as benchmarks/rta_zoo_throughput.py; peer: run-time-assurance's
  Docking3dExplicitOptimizationRTA.filter_control, one state per call;
- SIM (J2) and CPS plant agent-seconds simulated per second: 1 s control periods of N
  single-agent runs from distinct random starts under a bounded feedback law;
- training env steps per second, steady: brax PPO `train.py --preset paper` in a fresh
  process (benchmarks/train_throughput.py; left out by --quick or --no-training);
- sweep runs per minute: an Exp-3-style sweep (SIM plant, RTA on, timing jitter, r_c and
  waypoint-scale factors) in process, with its compile and compiled.

The header gives the versions, the CPU (lscpu model name), its cores, the 1-minute load
average at the start and at the end, the date and each section's time. Only columns with
data are printed: the peer columns with --peers.

Expected duration, from a cold compile cache (Dec 18 2026, AMD EPYC, 2 cores shared with
other jobs; the times grow with the load, and a warm cache shortens every compile):
  default: env 105 s, rta 99 s, plants 121 s, training 481 s, sweep 657 s: 1465 s in all
           (load average 11.7 at the start, 19.9 at the end)
  --quick: env 100 s, rta 73 s, plants 101 s, sweep 275 s: 549 s in all (load average 8.8
           at the start, 14.1 at the end)
  --peers: adds, per peer, --repeats windows of --peer-seconds after 5 warm-up calls, a
           fresh process, and a one-time install (not timed here: no peer installed)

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
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxsat import compile_cache  # noqa: E402  (imports no jax)
from jaxsat.activity import doing
from jaxsat.cli.heartbeat import Heartbeat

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


def bench_docking(n: int, steps: int, repeats: int) -> float:
    """Docking env steps per CPU-second of n envs, random actions (docking_throughput.py)."""
    from docking_throughput import batched_runner, timed

    _, cpu, _ = timed(batched_runner(n, steps), repeats)
    return n * steps / cpu


def bench_zoo(n: int, repeats: int) -> float:
    """RTA zoo docking3d-explicit-optimization calls per CPU-second, batch n
    (rta_zoo_throughput.py)."""
    from rta_zoo_throughput import jaxsat_rate

    return jaxsat_rate("docking3d-explicit-optimization", n, max(repeats, 5), 0)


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


def _cpu_model() -> str:
    """lscpu's model name (platform.processor() without lscpu)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        out = ""
    for line in out.splitlines():
        if line.startswith("Model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def _load1() -> float:
    """The 1-minute load average (uptime's first figure)."""
    return os.getloadavg()[0]


def render_table(head: dict, rows: list[dict]) -> str:
    """The printed table (Markdown): a header line (versions, CPU, cores, load at the start
    and the end, time per section), then one row per measured quantity.

    head: jaxsat, jax, devices, cpu, cores, load_start, load_end, date, repeats, sections
    ({section: seconds}), total_s, skipped (list of words). rows: quantity (name and unit in
    words), value (None: not measured, left out), setting, and peer (None, or a dict with
    status, and tool / what / rate when status is "ok"). The peer columns appear only when
    some row has a peer."""
    sections = ", ".join(f"{k} {v:.0f} s" for k, v in head["sections"].items())
    lines = [
        f"jaxsat {head['jaxsat']}, jax {head['jax']}; {head['cpu']}, {head['cores']} cores "
        f"({head['devices']}); load average (1 min) {head['load_start']:.1f} at the start, "
        f"{head['load_end']:.1f} at the end; {head['date']}; median of {head['repeats']} "
        f"timed runs after a warm-up; {head['total_s']:.0f} s in all ({sections})"
    ]
    if head.get("skipped"):
        lines.append(f"not measured: {'; '.join(head['skipped'])}")
    lines.append("")
    rows = [r for r in rows if r["value"] is not None or r.get("error")]
    peers = any(r.get("peer") is not None for r in rows)
    cols = ["quantity", "jaxsat", "setting"]
    if peers:
        cols += ["peer tool", "peer rate", "jaxsat / peer"]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "---|" * len(cols))
    for r in rows:
        val = f"failed: {r['error']}" if r["value"] is None else _fmt(r["value"])
        cells = [r["quantity"], val, r["setting"]]
        if peers:
            p = r.get("peer")
            if p is None:
                cells += ["", "", ""]
            elif p.get("status") != "ok":
                cells += [p["status"], "", ""]
            else:
                ratio = f"{r['value'] / p['rate']:,.0f}x" if r["value"] else ""
                cells += [
                    f"{p['tool']} ({p['what']}, Python {p['python']})",
                    _fmt(p["rate"]),
                    ratio,
                ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _peer_cpu(peer: dict | None, what: str) -> dict | None:
    """A peer result as calls per CPU-second (peer_bench measures both), named `what`."""
    if peer is None or peer.get("status") != "ok":
        return peer
    return {**peer, "rate": peer["cpu_rate"], "what": what}


def table_rows(res: dict, a) -> list[dict]:
    """The table's rows from the measured numbers (``main``'s res) and the options."""
    sw = res.get("sweep", {})
    return [
        {
            "quantity": "WaypointEnv steps per second, random actions",
            "value": res.get("env_random_steps_per_s"),
            "setting": f"{a.env_envs:,} envs x 200 steps, jit(scan(vmap(step))), float32",
        },
        {
            "quantity": "WaypointEnv steps per second, MLP policy",
            "value": res.get("env_steps_per_s"),
            "setting": "same, a 64x64 tanh MLP choosing the actions",
        },
        {
            "quantity": "docking env steps per CPU-second, random actions",
            "value": res.get("docking_steps_per_cpu_s"),
            "setting": f"make('docking'), {a.env_envs:,} envs x 200 steps (as "
            "benchmarks/docking_throughput.py)",
            "peer": _peer_cpu(res.get("peer_sas"), "Docking-v0, one env, steps per CPU-second"),
        },
        {
            "quantity": "RTA filter (RTAFilter) deputy solves per second",
            "value": res.get("rta_solves_per_s"),
            "setting": f"{a.rta_batch:,} two-deputy states, 2 QP passes per solve, float64",
        },
        {
            "quantity": "RTA zoo explicit ASIF calls per CPU-second",
            "value": res.get("zoo_calls_per_cpu_s"),
            "setting": f"docking3d-explicit-optimization, batch of {a.zoo_batch:,} (as "
            "benchmarks/rta_zoo_throughput.py)",
            "peer": _peer_cpu(
                res.get("peer_rta"),
                "Docking3dExplicitOptimizationRTA.filter_control, one state per call, "
                "calls per CPU-second",
            ),
        },
        {
            "quantity": "SIM (J2) plant agent-seconds simulated per second",
            "value": res.get("sim_agent_s_per_s"),
            "setting": f"{a.plant_runs:,} runs x 100 s",
        },
        {
            "quantity": "CPS plant agent-seconds simulated per second",
            "value": res.get("cps_agent_s_per_s"),
            "setting": f"{a.plant_runs:,} runs x 20 s",
        },
        {
            "quantity": "training env steps per second, steady",
            "value": res.get("train_steps_per_s"),
            "setting": f"train.py --preset paper --timesteps {a.train_timesteps:,}, fresh process",
            "error": res.get("train_error"),
        },
        {
            "quantity": "sweep runs per minute, compile included",
            "value": sw.get("cold_runs_per_min"),
            "setting": f"Exp-3-style, SIM plant + RTA, {sw.get('runs', a.sweep_runs):,} runs",
        },
        {
            "quantity": "sweep runs per minute, compiled",
            "value": sw.get("warm_runs_per_min"),
            "setting": "same, second run",
        },
    ]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--peers",
        action="store_true",
        help="also measure safe-autonomy-sims and run-time-assurance (installed once into "
        ".benchvenvs/; adds their columns)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smaller sizes (envs 4,096, RTA 2,048, zoo 2,000, plants 128, sweep 512) and no "
        "training row",
    )
    ap.add_argument("--no-training", action="store_true", help="leave out the training row")
    ap.add_argument(
        "--repeats", type=int, default=3, help="timed runs per row after a warm-up (default 3)"
    )
    ap.add_argument(
        "--env-envs", type=int, default=16384, help="envs of the env rows (default 16,384)"
    )
    ap.add_argument(
        "--rta-batch", type=int, default=8192, help="two-deputy states per RTAFilter call"
    )
    ap.add_argument("--zoo-batch", type=int, default=10000, help="states per RTA zoo filter call")
    ap.add_argument(
        "--plant-runs", type=int, default=512, help="single-agent runs of the plant rows"
    )
    ap.add_argument(
        "--sweep-runs", type=int, default=2048, help="runs of the sweep rows (default 2,048)"
    )
    ap.add_argument(
        "--train-timesteps",
        type=int,
        default=1_000_000,
        help="training budget for the steady steps/s (default 1e6; the paper preset's is 3e6)",
    )
    ap.add_argument(
        "--peer-seconds",
        type=float,
        default=5.0,
        help="length of each timed window of a peer, s (default 5)",
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    compile_cache.add_option(ap)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    compile_cache.configure(enabled=not a.no_cache)
    jax.config.update("jax_enable_x64", True)  # the RTA and the SIM plant are float64
    if a.quick:
        a.env_envs, a.rta_batch, a.zoo_batch, a.plant_runs, a.sweep_runs = (
            4096,
            2048,
            2000,
            128,
            512,
        )
        a.no_training = True

    def log(s):
        print(s, file=sys.stderr, flush=True)

    res: dict = {}
    sections: dict = {}
    head = {
        "load_start": _load1(),
        "date": time.strftime("%b %d %Y %H:%M UTC", time.gmtime()),
        "skipped": [],
    }
    t_all = time.perf_counter()

    def section(name: str, what: str):
        log(f"{name} ...")
        sections[name] = time.perf_counter()
        return doing(f"{name}: {what}")

    def done(name: str):
        sections[name] = time.perf_counter() - sections[name]

    with Heartbeat():
        with section("env", "WaypointEnv and docking env, compile and timed runs"):
            res["env_random_steps_per_s"] = bench_env(a.env_envs, 200, a.repeats, "random")
            res["env_steps_per_s"] = bench_env(a.env_envs, 200, a.repeats, "mlp")
            res["docking_steps_per_cpu_s"] = bench_docking(a.env_envs, 200, a.repeats)
        done("env")
        with section("rta", "RTAFilter and the zoo's explicit ASIF, compile and timed calls"):
            res["rta_solves_per_s"] = bench_rta(a.rta_batch, a.repeats)
            res["zoo_calls_per_cpu_s"] = bench_zoo(a.zoo_batch, a.repeats)
        done("rta")
        with section("plants", "SIM and CPS plants, compile and timed runs"):
            res["sim_agent_s_per_s"] = bench_plant("sim", a.plant_runs, 100, a.repeats)
            res["cps_agent_s_per_s"] = bench_plant("cps", a.plant_runs, 20, a.repeats)
        done("plants")
        if not a.no_training:
            with section("training", "a fresh train.py process, compile and training"):
                try:
                    tr = bench_training(a.train_timesteps)
                    res["train_steps_per_s"] = tr["steady_sps"]
                except Exception as e:  # noqa: BLE001 - reported in the table
                    res["train_steps_per_s"] = None
                    res["train_error"] = str(e)[-200:]
            done("training")
        else:
            head["skipped"].append("training (--quick or --no-training)")
        with section("sweep", "the sweep cold (compile included), then warm"):
            res["sweep"] = bench_sweep(a.sweep_runs, max(1, a.repeats - 1))
        done("sweep")
        if a.peers:
            with section("peers", "safe-autonomy-sims and run-time-assurance, timed windows"):
                res["peer_sas"] = bench_peer("sas", a.peer_seconds, a.repeats, log)
                res["peer_rta"] = bench_peer("rta", a.peer_seconds, a.repeats, log)
            done("peers")

    head.update(
        jaxsat=jaxsat.__version__,
        jax=jax.__version__,
        devices=f"{jax.device_count()} {jax.devices()[0].platform} device(s)",
        cpu=_cpu_model(),
        cores=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        load_end=_load1(),
        repeats=a.repeats,
        sections={k: v for k, v in sections.items()},
        total_s=time.perf_counter() - t_all,
    )
    print(render_table(head, table_rows(res, a)))
    if a.json:
        a.json.write_text(json.dumps({"head": head, **res}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
