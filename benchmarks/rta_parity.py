"""jaxsat's RTA zoo against run-time-assurance 1.18.6, state by state and in closed loop.

    python benchmarks/rta_parity.py                  # 10,000 random states per filter
    python benchmarks/rta_parity.py --states 2000 --filters docking3d-explicit-optimization

The peer is installed once into .benchvenvs/rta-parity (git-ignored; run-time-assurance 1.18.6
and safe-autonomy-simulation 2.2.1 without their dependencies over jax 0.4.38, numpy 1.26,
diffrax < 0.7: the two pin numpy 2 and 1.26) and runs in a subprocess
(benchmarks/rta_parity_peer.py) on states written to .npz; jaxsat never imports it. The peer
runs with JAX_ENABLE_X64=1 (its default is float32 rows; --peer-float32 compares that).

Random states (per filter, seeded): distance r = 10^U(0, 3.5) m in a uniform direction, speed
U(0, 1.5) times the docking limit v0 + v1 r in a uniform direction, u_des U(-1, 1) N per axis.
Reported: ASIF -- the largest |u_jaxsat - u_peer| where the peer's quadprog solves, the states
where it fails (its SolverWarning: it passes u_des) with jaxsat's hard-row violation there,
intervening and active-set agreement; Simplex -- the switch decisions that differ and the
largest action difference. Closed loop (3D filters): the peer's own test start
(test/docking_rta/test_docking_rta_3d.py:40-50: 10 km, theta 5.829, gamma 1.24, LQR desired
control, 1 s steps, stop within 1 m or at 5000 s): the largest position difference of the two
trajectories and the smallest value of each constraint (without bias) along jaxsat's.
Writes a JSON summary (--out) and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from jaxsat.rta import zoo  # noqa: E402
from jaxsat.rta.zoo.backup import CWHSystem  # noqa: E402

HERE = Path(__file__).resolve().parent
VENV = HERE.parent / ".benchvenvs" / "rta-parity"
INSTALL = [
    [
        "jax[cpu]==0.4.38",
        "jaxlib==0.4.38",
        "numpy==1.26.4",
        "scipy",
        "quadprog",
        "pydantic",
        "matplotlib",
        "diffrax>=0.6.1,<0.7",
        "pint",
        "scikit-learn",
    ],
    ["--no-deps", "run-time-assurance==1.18.6", "safe-autonomy-simulation==2.2.1"],
]
# the zoo names that are the peer's classes ("lincs" is jaxsat's own)
PEER_FILTERS = [
    name
    for name in zoo.names()
    if name
    not in (
        "lincs",
        "docking3d-latched-switching",
        "docking3d-delta-v-switching",
        "multi-docking3d-explicit-optimization",
    )
]
SOLVE_TOL = 1e-6  # N: parity of ASIF actions where the peer solves
FEAS_TOL = 1e-6  # jaxsat's hard-row violation above which it reports an infeasible QP


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def ensure_peer() -> Path:
    py = VENV / "bin" / "python"
    stamp = VENV / ".installed"
    if stamp.is_file():
        return py
    log(f"installing run-time-assurance 1.18.6 into {VENV} (one time) ...")
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(VENV)], check=True)
    for args in INSTALL:
        subprocess.run([str(py), "-m", "pip", "install", "-q", *args], check=True)
    stamp.write_text("\n".join(" ".join(a) for a in INSTALL) + "\n")
    return py


def run_peer(py: Path, mode: str, inp: dict, x64: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, **inp)
        env = dict(os.environ, JAX_ENABLE_X64="1" if x64 else "0", JAX_PLATFORMS="cpu")
        env.pop("XLA_FLAGS", None)
        p = subprocess.run(
            [str(py), str(HERE / "rta_parity_peer.py"), mode, str(src), str(dst)],
            capture_output=True,
            text=True,
            env=env,
        )
        if p.returncode:
            raise RuntimeError(f"peer failed ({mode} {inp['name']}): {p.stderr[-800:]}")
        return dict(np.load(dst, allow_pickle=False))


def random_states(rng, n: int, dim: int, v0: float, v1: float):
    """(states (n, 2 dim), u_des (n, dim)) as in the module docstring."""

    def unit(k):
        v = rng.normal(size=(n, k))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    r = 10.0 ** rng.uniform(0.0, 3.5, n)
    speed = rng.uniform(0.0, 1.5, n) * (v0 + v1 * r)
    states = np.concatenate([unit(dim) * r[:, None], unit(dim) * speed[:, None]], axis=1)
    return states, rng.uniform(-1.0, 1.0, (n, dim))


def inspection_states(rng, n: int):
    """(states (n, 8), u_des (n, 3)): distance U(5, 1200) m (inside the chief's 10 m and
    beyond r_max 1000 m too), speed U(0, 1.5) m/s, Sun angle U(0, 2 pi), delta-v U(0, 20) m/s."""
    p = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    p *= (rng.uniform(5.0, 1200.0, n) / np.linalg.norm(p, axis=1))[:, None]
    v *= (rng.uniform(0.0, 1.5, n) / np.linalg.norm(v, axis=1))[:, None]
    extra = np.stack([rng.uniform(0.0, 2 * np.pi, n), rng.uniform(0.0, 20.0, n)], 1)
    return np.concatenate([p, v, extra], 1), rng.uniform(-1.0, 1.0, (n, 3))


def states_for(name: str, filt, rng, n: int):
    if name == "inspection1v1":
        return inspection_states(rng, n)
    dim = filt.system.dim
    return random_states(rng, n, dim, 0.2, (4.0 if dim == 3 else 2.0) * filt.system.n)


def compare_random(name: str, n: int, seed: int, py: Path, x64: bool) -> dict:
    filt = zoo.make(name)
    states, u_des = states_for(name, filt, np.random.default_rng(seed), n)
    u, info = filt(states, u_des, 1.0)
    u = np.asarray(u)
    peer = run_peer(
        py, "random", {"name": name, "states": states, "u_des": u_des, "step_size": 1.0}, x64
    )
    diff = np.max(np.abs(u - peer["u"]), axis=1)
    out = {
        "states": n,
        "peer_cpu_s": float(peer["cpu_s"]),
        "peer_default_error": str(peer["default_error"]),
    }
    inter_diff = np.asarray(info.active) != peer["intervening"]
    if hasattr(filt, "gamma"):  # an ASIF kind
        failed = peer["failed"]
        infeas = np.asarray(info.violation) > FEAS_TOL
        ok = ~failed
        names = filt.names
        # The peer's active set (quadprog's, asif.py:252-257) mapped to jaxsat's names.
        agree = 0
        for i in np.flatnonzero(ok & ~infeas):
            pa = {s for s in str(peer["active"][i]).split(",") if s}
            pa = {"u_box" if s[:1] == "u" and s[1:2].isdigit() else s for s in pa}
            ja = {names[j] for j in np.flatnonzero(np.asarray(info.binding[i]))}
            agree += pa == ja
        out.update(
            peer_solved=int(ok.sum()),
            max_abs_diff_where_peer_solves=float(diff[ok].max()) if ok.any() else None,
            over_tol_where_peer_solves=int(np.sum(diff[ok] > SOLVE_TOL)),
            peer_failed=int(failed.sum()),
            jaxsat_infeasible=int(infeas.sum()),
            both_infeasible=int(np.sum(failed & infeas)),
            peer_failed_jaxsat_feasible=int(np.sum(failed & ~infeas)),
            peer_solved_jaxsat_infeasible=int(np.sum(ok & infeas)),
            jaxsat_violation_where_peer_fails_max=float(np.asarray(info.violation)[failed].max())
            if failed.any()
            else None,
            jaxsat_vs_peer_where_peer_fails_max=float(diff[failed].max()) if failed.any() else None,
            intervening_mismatch_where_peer_solves=int(np.sum(inter_diff[ok])),
            active_set_agree=int(agree),
            active_set_compared=int(np.sum(ok & ~infeas)),
        )
    else:
        out.update(
            switch_mismatch=int(np.sum(inter_diff)),
            switched=int(np.sum(peer["intervening"])),
            max_abs_diff=float(diff.max()),
        )
    return out


def lqr_desired():
    A, B = CWHSystem(3, 12.0, 0.001027).matrices()
    P = scipy.linalg.solve_continuous_are(A, B, 0.05 * np.eye(6), 1000.0 * np.eye(3))
    return -np.linalg.solve(1000.0 * np.eye(3), B.T @ P)


def jaxsat_closed_loop(filt, x0, steps: int):
    """The peer's test loop in jaxsat: scan of (desired LQR, filter, exact ZOH step); a
    stateful filter (latched) carries its state from ``init``."""
    K = jnp.asarray(lqr_desired())
    sys_ = filt.system
    stateful = hasattr(filt, "init")

    def body(carry, _):
        x, fs = carry
        u_d = jnp.clip(K @ x, -1.0, 1.0)
        if stateful:
            u, info, fs = filt.step(fs, x[None], u_d[None], 1.0)
        else:
            u, info = filt(x[None], u_d[None], 1.0)
        x1 = sys_.step(x, u[0], 1.0)
        return (x1, fs), (x1, u[0], info.active[0])

    fs0 = filt.init((1,)) if stateful else None
    run = jax.jit(lambda x: jax.lax.scan(body, (x, fs0), None, length=steps)[1])
    xs, us, act = run(x0)
    xs = np.concatenate([np.asarray(x0)[None], np.asarray(xs)])
    inside = np.flatnonzero(np.linalg.norm(xs[1:, :3], axis=1) < 1.0)
    end = (inside[0] + 1) if inside.size else steps
    return xs[: end + 1], np.asarray(us)[:end], np.asarray(act)[:end]


def compare_closed_loop(name: str, py: Path, x64: bool, steps: int = 5000) -> dict:
    th, ga = 5.829, 1.24
    x0 = np.array(
        [1e4 * np.cos(th) * np.cos(ga), 1e4 * np.sin(th) * np.cos(ga), 1e4 * np.sin(ga), 0, 0, 0]
    )
    filt = zoo.make(name)
    xs, us, act = jaxsat_closed_loop(filt, jnp.asarray(x0), steps)
    peer = run_peer(
        py, "closed-loop", {"name": name, "x0": x0, "steps": steps, "step_size": 1.0}, x64
    )
    m = min(len(xs), len(peer["states"]))
    pos = np.max(np.linalg.norm(xs[:m, :3] - peer["states"][:m, :3], axis=1))
    cons = getattr(filt, "simplex", filt).constraints
    mins = {c.name: float(np.min(np.asarray(c.raw(jnp.asarray(xs))))) for c in cons}
    peer_mins = {
        c.name: float(np.min(np.asarray(c.raw(jnp.asarray(peer["states"]))))) for c in cons
    }
    return {
        "steps_jaxsat": len(xs) - 1,
        "steps_peer": len(peer["states"]) - 1,
        "max_position_diff_m": float(pos),
        "intervening_mismatch": int(np.sum(act[: m - 1] != peer["intervening"][: m - 1])),
        "min_constraint_jaxsat": mins,
        "min_constraint_peer": peer_mins,
        "peer_solver_failures": int(np.sum(peer["failed"])),
        "jaxsat_final_distance_m": float(np.linalg.norm(xs[-1, :3])),
    }


def compare_deputy(n: int, seed: int, py: Path, x64: bool) -> dict:
    """The deputy-deputy collision and PSM constraints (jaxsat.rta.zoo.multiagent) against the
    peer's (inspection_3d.py:300-474) on n joint states of two deputies 0.3..30 m apart:
    values and gradients."""
    from jaxsat.rta.zoo.multiagent import deputy_collision, deputy_psm

    rng = np.random.default_rng(seed)
    own = np.concatenate([rng.normal(size=(n, 3)) * 100.0, rng.normal(size=(n, 3)) * 0.2], 1)
    d = rng.normal(size=(n, 3))
    d *= (10.0 ** rng.uniform(-0.5, 1.5, n) / np.linalg.norm(d, axis=1))[:, None]
    states = np.concatenate([own, own + np.concatenate([d, rng.normal(size=(n, 3)) * 0.3], 1)], 1)
    R, a_max = 10.0, 0.03  # the peer's 2 x 5 m deputy radius; a braking bound
    peer = run_peer(
        py, "deputy", {"name": "deputy", "states": states, "radius": R, "a_max": a_max}, x64
    )
    x = jnp.asarray(states)
    fns = {
        "collision": lambda s: deputy_collision(s, index=1, radius=R, a_max=a_max),
        "psm": lambda s: deputy_psm(s, index=1, radius=R, n=0.001027, dt=1.0, steps=100),
    }
    out = {"states": n}
    for k, f in fns.items():
        val = np.asarray(jax.jit(f)(x))
        grad = np.asarray(jax.jit(jax.vmap(jax.grad(f)))(x))
        out[f"{k}_max_value_diff"] = float(np.max(np.abs(val - peer[f"{k}_value"])))
        out[f"{k}_max_grad_diff"] = float(np.max(np.abs(grad - peer[f"{k}_grad"])))
        out[f"{k}_negative_states"] = int(np.sum(peer[f"{k}_value"] < 0))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--filters", nargs="*", default=PEER_FILTERS)
    ap.add_argument("--no-closed-loop", action="store_true")
    ap.add_argument("--peer-float32", action="store_true", help="the peer's default precision")
    ap.add_argument(
        "--members",
        action="store_true",
        help="only the members the peer's docking classes lack: deputy-deputy constraints "
        "and the latched Simplex (closed loop)",
    )
    ap.add_argument("--out", default="results/rta_parity.json")
    a = ap.parse_args(argv)
    py = ensure_peer()
    if a.members:
        res = {
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "cpu": _cpu(),
            "load": os.getloadavg(),
            "peer_x64": not a.peer_float32,
            "deputy": compare_deputy(a.states, a.seed, py, not a.peer_float32),
            "closed_loop": {
                "docking3d-latched-switching": compare_closed_loop(
                    "docking3d-latched-switching", py, not a.peer_float32
                )
            },
        }
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
        print(json.dumps(res, indent=1))
        return
    x64 = not a.peer_float32
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": _cpu(),
        "load": os.getloadavg(),
        "peer_x64": x64,
        "random": {},
        "closed_loop": {},
    }
    for i, name in enumerate(a.filters):
        log(f"random states: {name} ...")
        res["random"][name] = compare_random(name, a.states, a.seed + i, py, x64)
        log(json.dumps(res["random"][name]))
        if not a.no_closed_loop and name.startswith("docking3d"):
            log(f"closed loop: {name} ...")
            res["closed_loop"][name] = compare_closed_loop(name, py, x64)
            log(json.dumps(res["closed_loop"][name]))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))


def _cpu() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


if __name__ == "__main__":
    main()
