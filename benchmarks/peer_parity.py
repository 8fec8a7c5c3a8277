"""Step-for-step parity of jaxsat's docking (peer_compatible=True) with safe-autonomy-sims.

    python benchmarks/peer_parity.py [--seeds 50] [--steps 200] [--dtype float32]
                                     [--tasks ...] [--traces DIR] [--json OUT]

Installs safe-autonomy-sims 4.2.3 into .benchvenvs/sas once (as ``benchmarks/run.py --peers``:
safe-autonomy-simulation 2.2.1 and its dependencies, then the sims package with --no-deps; it
needs Python 3.10) and runs ``benchmarks/peer_bench.py docking-trace`` there in a subprocess:
per seed the peer's ``Docking-v0`` reset(seed) start and its response to a sequence of uniform
random actions. jaxsat's ``make("docking", peer_compatible=True)`` then starts from the same
state (``reset_to``) and takes the same actions (all seeds in one jit(vmap(scan))); jaxsat never
imports the peer. Three families of episodes, each --seeds long: full-range actions (episodes
end by the summed speed-limit violation), actions scaled by 0.1 (many run all --steps), and
starts 1-4 m from the chief closing at 0.02-0.4 m/s with actions scaled by 0.01 (they dock or
crash). Per family, over every step both took: the largest position, velocity, observation and
reward difference, and whether every end step and end status agree. The same three families
then run on the peer's PettingZoo ``MultiDockingEnv`` (2 deputies) against
``make("multi-docking", peer_compatible=True, num_deputies=2)``. Exit status 1 when a bound
fails (positions 1e-3 m, velocities 1e-5 m/s, rewards 1e-4).

--tasks picks among docking, multi-docking, inspection and weighted-inspection (default: all).
The inspection tasks run three families on ``peer_bench.py inspection-trace`` against
``make("inspection" | "weighted-inspection", peer_compatible=True)``: full-range actions,
actions x 0.1, and starts 16-40 m out closing (x 0.05); besides the bounds above the inspected
counts must agree at reset and every step, the observation's first 8 numbers within 1e-3 (the
k-means direction is reported, not bounded). --traces DIR keeps the peer's inspection traces
(minutes of peer time each) and reuses them.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from run import ROOT, ensure_peer

from jaxsat.envs import make
from jaxsat.envs.docking import STATUS_NAMES

HERE = Path(__file__).resolve().parent
BOUNDS = {"position_m": 1e-3, "velocity_m_s": 1e-5, "reward": 1e-4}
FAMILIES = {"uniform": (1.0, False), "small": (0.1, False), "near": (0.01, True)}


def peer_trace(py: Path, seeds: int, steps: int, scale: float, near: bool, multi=False) -> dict:
    which = "multidocking-trace" if multi else "docking-trace"
    cmd = [str(py), str(HERE / "peer_bench.py"), which, "--seeds", str(seeds)]
    cmd += ["--steps", str(steps), "--action-scale", str(scale)] + (["--near"] if near else [])
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode:
        raise SystemExit(f"peer trace failed: {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def jaxsat_trace(env, starts: np.ndarray, actions: np.ndarray, multi: bool = False):
    """starts (S, [N,] 6), actions (S, T, [N,] 3) -> per-step states (S, T, [N,] 6), obs
    (S, T, [N,] 8), rewards, terminated, truncated, status (S, T, [N])."""

    def one(start, acts):
        s0 = env.reset_to(start, jax.random.PRNGKey(0))

        def body(s, a):
            s = env.step(s, a)
            rel = env.plant.true_state(s.pipeline_state.plant)
            rel = rel if multi else rel[0]
            out = (rel, s.obs, s.reward, s.info["terminated"], s.info["truncated"])
            return s, out + (s.info["status"],)

        return jax.lax.scan(body, s0, acts)[1]

    dt = env.params.dtype
    run = jax.jit(jax.vmap(one))
    out = run(jnp.asarray(starts, dt), jnp.asarray(actions, dt))
    return [np.asarray(x) for x in out]


def compare(env, trace: dict, steps: int) -> dict:
    runs = trace["runs"]
    S = len(runs)
    starts = np.array([r["start"] for r in runs])
    actions = np.zeros((S, steps, 3), np.float32)
    for i, r in enumerate(runs):
        actions[i, : len(r["actions"])] = r["actions"]
    t0 = time.perf_counter()
    states, obs, rew, term, trunc, status = jaxsat_trace(env, starts, actions)
    worst = {"position_m": 0.0, "velocity_m_s": 0.0, "obs": 0.0, "reward": 0.0}
    end_ok = status_ok = 0
    ends = {}
    for i, r in enumerate(runs):
        k = len(r["actions"])
        ps = np.array(r["states"])
        worst["position_m"] = max(
            worst["position_m"], float(np.abs(states[i, :k, :3] - ps[:, :3]).max())
        )
        worst["velocity_m_s"] = max(
            worst["velocity_m_s"], float(np.abs(states[i, :k, 3:] - ps[:, 3:]).max())
        )
        worst["obs"] = max(worst["obs"], float(np.abs(obs[i, :k] - np.array(r["obs"])).max()))
        worst["reward"] = max(
            worst["reward"], float(np.abs(rew[i, :k] - np.array(r["reward"])).max())
        )
        done = (term[i] > 0) | (trunc[i] > 0)
        j_end = int(np.argmax(done)) + 1 if done.any() else None
        peer_end = k if (r["terminated"][-1] or r["truncated"][-1]) else None
        if j_end == peer_end:
            end_ok += 1
        mine = STATUS_NAMES[int(status[i, k - 1])]
        same = mine == r["status"] and bool(term[i, k - 1]) == r["terminated"][-1]
        same &= bool(trunc[i, k - 1]) == r["truncated"][-1]
        status_ok += same
        ends[r["status"]] = ends.get(r["status"], 0) + 1
    return {
        "episodes": S,
        "steps_compared": int(sum(len(r["actions"]) for r in runs)),
        "end_statuses": ends,
        "worst": worst,
        "end_step_agree": end_ok,
        "end_status_agree": status_ok,
        "jaxsat_seconds": time.perf_counter() - t0,
    }


def compare_multi(env, trace: dict, steps: int) -> dict:
    """As ``compare`` for MultiDocking-v0 traces (every deputy's state, reward and status)."""
    runs = trace["runs"]
    S, N = len(runs), len(runs[0]["start"])
    starts = np.array([r["start"] for r in runs])
    actions = np.zeros((S, steps, N, 3), np.float32)
    for i, r in enumerate(runs):
        actions[i, : len(r["actions"])] = r["actions"]
    t0 = time.perf_counter()
    states, obs, rew, term, trunc, status = jaxsat_trace(env, starts, actions, multi=True)
    done = np.asarray(jax.device_get(_episode_done(env, starts, actions)))
    worst = {"position_m": 0.0, "velocity_m_s": 0.0, "obs": 0.0, "reward": 0.0}
    end_ok = status_ok = 0
    ends = {}
    for i, r in enumerate(runs):
        k = len(r["actions"])
        ps = np.array(r["states"])
        d = np.abs(states[i, :k] - ps)
        worst["position_m"] = max(worst["position_m"], float(d[..., :3].max()))
        worst["velocity_m_s"] = max(worst["velocity_m_s"], float(d[..., 3:].max()))
        worst["obs"] = max(worst["obs"], float(np.abs(obs[i, :k] - np.array(r["obs"])).max()))
        worst["reward"] = max(
            worst["reward"], float(np.abs(rew[i, :k] - np.array(r["reward"])).max())
        )
        j_end = int(np.argmax(done[i])) + 1 if done[i].any() else None
        end_ok += j_end == (k if r["ended"] else None)
        mine = [STATUS_NAMES[int(c)] for c in status[i, k - 1]]
        same = mine == r["status"]
        same &= [bool(x) for x in term[i, k - 1]] == r["terminated"][-1]
        same &= [bool(x) for x in trunc[i, k - 1]] == r["truncated"][-1]
        status_ok += same
        key = " / ".join(r["status"])
        ends[key] = ends.get(key, 0) + 1
    return {
        "episodes": S,
        "deputies": N,
        "steps_compared": int(sum(len(r["actions"]) for r in runs)),
        "end_statuses": ends,
        "worst": worst,
        "end_step_agree": end_ok,
        "end_status_agree": status_ok,
        "jaxsat_seconds": time.perf_counter() - t0,
    }


def _episode_done(env, starts, actions):
    """done (S, T) of the multi-deputy episodes (one flag per step)."""

    def one(start, acts):
        s0 = env.reset_to(start, jax.random.PRNGKey(0))
        return jax.lax.scan(lambda s, a: (env.step(s, a),) * 2, s0, acts)[1].done

    return jax.jit(jax.vmap(one))(jnp.asarray(starts, env.params.dtype), jnp.asarray(actions))


INSPECTION_FAMILIES = {"uniform": (1.0, False), "small": (0.1, False), "near": (0.05, True)}


def peer_inspection_trace(py, seeds, steps, scale, near, weighted, cache: Path | None) -> dict:
    """The peer's inspection trace (``peer_bench.py inspection-trace``), kept in cache (a
    folder) and reused from there when present."""
    tag = "inspection" + ("-weighted" if weighted else "") + f"-{seeds}x{steps}-{scale}"
    tag += "-near" if near else ""
    if cache is not None and (cache / f"{tag}.json").is_file():
        return json.loads((cache / f"{tag}.json").read_text())
    cmd = [str(py), str(HERE / "peer_bench.py"), "inspection-trace", "--seeds", str(seeds)]
    cmd += ["--steps", str(steps), "--action-scale", str(scale)]
    cmd += (["--near"] if near else []) + (["--weighted"] if weighted else [])
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode:
        raise SystemExit(f"peer trace failed: {p.stderr.strip()[-400:]}")
    line = p.stdout.strip().splitlines()[-1]
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / f"{tag}.json").write_text(line)
    return json.loads(line)


def compare_inspection(env, trace: dict, steps: int) -> dict:
    """Inspection traces against ``make("inspection" | "weighted-inspection",
    peer_compatible=True)``: states, rewards, inspected counts (and weights) every step, the
    observation's first 8 numbers (state, Sun angle, count), the k-means direction (reported,
    not bounded: the peer's first clustering starts from identical centres and breaks the
    ties by rounding), end step and status."""
    runs = trace["runs"]
    S, weighted = len(runs), env.weighted
    dt = env.params.dtype
    starts = jnp.asarray(np.array([r["start"] for r in runs]), dt)
    sun = jnp.asarray(np.array([r["sun"] for r in runs]), dt)
    pv = jnp.asarray(np.array([r.get("priority", [1.0, 0.0, 0.0]) for r in runs]), dt)
    actions = np.zeros((S, steps, 3), np.float32)
    for i, r in enumerate(runs):
        actions[i, : len(r["actions"])] = r["actions"]

    def one(start, a0, p0, acts, key):
        s0 = env.reset_to(start, a0, p0, key) if weighted else env.reset_to(start, a0, key)

        def body(s, a):
            s = env.step(s, a)
            st = s.pipeline_state
            w = jnp.sum(st.weights * st.inspected)
            out = (env.plant.true_state(st.plant)[0], s.obs, s.reward, s.info["terminated"])
            return s, out + (s.info["truncated"], s.info["status"], s.info["inspected"], w)

        return s0.info["inspected"], jax.lax.scan(body, s0, acts)[1]

    t0 = time.perf_counter()
    keys = jax.random.split(jax.random.PRNGKey(0), S)
    count0, out = jax.jit(jax.vmap(one))(starts, sun, pv, jnp.asarray(actions, dt), keys)
    count0 = np.asarray(count0)
    states, obs, rew, term, trunc, status, count, weight = (np.asarray(x) for x in out)
    worst = {"position_m": 0.0, "velocity_m_s": 0.0, "reward": 0.0, "obs_state_sun_count": 0.0}
    if weighted:
        worst["weight"] = worst["obs_priority_weight"] = 0.0
    end_ok = status_ok = count_ok = 0
    dirs = dirs_ok = 0
    ends = {}
    for i, r in enumerate(runs):
        k = len(r["actions"])
        ps, po = np.array(r["states"]), np.array(r["obs"])
        worst["position_m"] = max(
            worst["position_m"], float(np.abs(states[i, :k, :3] - ps[:, :3]).max())
        )
        worst["velocity_m_s"] = max(
            worst["velocity_m_s"], float(np.abs(states[i, :k, 3:] - ps[:, 3:]).max())
        )
        worst["reward"] = max(
            worst["reward"], float(np.abs(rew[i, :k] - np.array(r["reward"])).max())
        )
        worst["obs_state_sun_count"] = max(
            worst["obs_state_sun_count"], float(np.abs(obs[i, :k, :8] - po[:, :8]).max())
        )
        if weighted:
            worst["weight"] = max(worst["weight"], float(np.abs(weight[i, :k] - r["weight"]).max()))
            worst["obs_priority_weight"] = max(
                worst["obs_priority_weight"], float(np.abs(obs[i, :k, 11:15] - po[:, 11:15]).max())
            )
        count_ok += bool(count0[i] == r["count0"] and (count[i, :k] == r["count"]).all())
        dirs += k
        dirs_ok += int((np.abs(obs[i, :k, 8:11] - po[:, 8:11]).max(-1) < 1e-3).sum())
        done = (term[i] > 0) | (trunc[i] > 0)
        j_end = int(np.argmax(done)) + 1 if done.any() else None
        end_ok += j_end == (k if (r["terminated"][-1] or r["truncated"][-1]) else None)
        same = STATUS_NAMES[int(status[i, k - 1])] == r["status"]
        same &= bool(term[i, k - 1]) == r["terminated"][-1]
        status_ok += same & (bool(trunc[i, k - 1]) == r["truncated"][-1])
        ends[r["status"]] = ends.get(r["status"], 0) + 1
    return {
        "episodes": S,
        "steps_compared": int(sum(len(r["actions"]) for r in runs)),
        "end_statuses": ends,
        "worst": worst,
        "inspected_counts_agree": count_ok,
        "end_step_agree": end_ok,
        "end_status_agree": status_ok,
        "kmeans_direction_within_1e-3": dirs_ok / max(dirs, 1),
        "jaxsat_seconds": time.perf_counter() - t0,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--json", type=Path, default=None, help="also write the result here")
    ap.add_argument(
        "--tasks",
        nargs="+",
        choices=["docking", "multi-docking", "inspection", "weighted-inspection"],
        default=["docking", "multi-docking", "inspection", "weighted-inspection"],
    )
    ap.add_argument(
        "--traces", type=Path, default=None, help="keep the peer's inspection traces here"
    )
    a = ap.parse_args(argv)
    if a.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    py, why = ensure_peer("sas", lambda s: print(s, file=sys.stderr, flush=True))
    if py is None:
        print(f"peer not available: {why}", file=sys.stderr)
        return 2
    env = make("docking", peer_compatible=True, dtype=a.dtype)
    res = {"dtype": a.dtype, "seeds": a.seeds, "steps": a.steps, "families": {}}
    ok = True
    for name, (scale, near) in FAMILIES.items() if "docking" in a.tasks else ():
        trace = peer_trace(py, a.seeds, a.steps, scale, near)
        res["peer"] = {"versions": trace["versions"], "python": trace["python"]}
        c = compare(env, trace, a.steps)
        res["families"][name] = c
        ok &= all(c["worst"][k] <= b for k, b in BOUNDS.items())
        ok &= c["end_step_agree"] == c["end_status_agree"] == c["episodes"]
        print(f"{name:>8}: {json.dumps(c)}", file=sys.stderr)
    multi = make("multi-docking", peer_compatible=True, num_deputies=2, dtype=a.dtype)
    for name, (scale, near) in FAMILIES.items() if "multi-docking" in a.tasks else ():
        trace = peer_trace(py, a.seeds, a.steps, scale, near, multi=True)
        c = compare_multi(multi, trace, a.steps)
        res["families"]["multi-" + name] = c
        ok &= all(c["worst"][k] <= b for k, b in BOUNDS.items())
        ok &= c["end_step_agree"] == c["end_status_agree"] == c["episodes"]
        print(f"multi-{name:>8}: {json.dumps(c)}", file=sys.stderr)
    for task in ("inspection", "weighted-inspection"):
        if task not in a.tasks:
            continue
        ienv = make(task, peer_compatible=True, dtype=a.dtype)
        for name, (scale, near) in INSPECTION_FAMILIES.items():
            trace = peer_inspection_trace(
                py, a.seeds, a.steps, scale, near, ienv.weighted, a.traces
            )
            res["peer"] = {"versions": trace["versions"], "python": trace["python"]}
            c = compare_inspection(ienv, trace, a.steps)
            res["families"][f"{task}-{name}"] = c
            ok &= all(c["worst"][k] <= b for k, b in BOUNDS.items())
            ok &= c["worst"]["obs_state_sun_count"] <= 1e-3
            ok &= c["end_step_agree"] == c["end_status_agree"] == c["episodes"]
            ok &= c["inspected_counts_agree"] == c["episodes"]
            print(f"{task}-{name}: {json.dumps(c)}", file=sys.stderr)
    res["machine"] = {"cpu": _cpu(), "load": _load(), "python": platform.python_version()}
    res["jax"] = jax.__version__
    res["pass"] = bool(ok)
    print(json.dumps(res, indent=1))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0 if ok else 1


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if "Model name" in ln)
    except (OSError, StopIteration):
        return platform.processor()


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


if __name__ == "__main__":
    sys.exit(main())
