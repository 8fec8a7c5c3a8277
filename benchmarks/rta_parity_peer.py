"""The peer side of benchmarks/rta_parity.py: run-time-assurance 1.18.6 in its own venv.

    <venv>/bin/python benchmarks/rta_parity_peer.py random IN.npz OUT.npz
    <venv>/bin/python benchmarks/rta_parity_peer.py closed-loop IN.npz OUT.npz
    <venv>/bin/python benchmarks/rta_parity_peer.py deputy IN.npz OUT.npz

IN.npz holds ``name`` (a zoo name) and, for ``random``, ``states`` (N, d), ``u_des`` (N, k),
``step_size``; for ``closed-loop``, ``x0`` (6,), ``steps``, ``step_size``; for ``deputy``,
``states`` (N, 12) joint states of two deputies, ``radius``, ``a_max`` (the deputy-deputy
constraints' values and gradients). OUT.npz: the peer's
filtered actions, intervening flags, the constraints it reports (ASIF: quadprog's active set,
``constraints_causing_intervention``, asif.py:252-257), solver failures (its SolverWarning,
asif.py:259-264) and the process CPU seconds of the calls; closed-loop also the states.
Imports only the peer (never jaxsat); run with JAX_ENABLE_X64 set as the caller decides.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np
import scipy
from run_time_assurance.zoo.cwh import docking_2d, docking_3d, inspection_1v1, inspection_3d
from run_time_assurance.zoo.cwh.utils import generate_cwh_matrices
from safe_autonomy_simulation.dynamics import LinearODEDynamics
from safe_autonomy_simulation.sims.spacecraft.defaults import M_DEFAULT, N_DEFAULT

# The implicit ASIF's default jit settings trace its numpy ODE step and fail
# (TracerArrayConversionError at rta/asif.py:922-923); these keep the peer's math and jit the
# row construction only.
_IMPLICIT_ASIF_JIT = {
    "generate_ineq_constraint_mats": True,
    "pred_state": False,
    "integrate": False,
}

CLASSES = {
    "docking3d-explicit-switching": (docking_3d.Docking3dExplicitSwitchingRTA, {}),
    "docking3d-implicit-switching": (docking_3d.Docking3dImplicitSwitchingRTA, {}),
    "docking3d-explicit-optimization": (docking_3d.Docking3dExplicitOptimizationRTA, {}),
    "docking3d-implicit-optimization": (
        docking_3d.Docking3dImplicitOptimizationRTA,
        {"jit_compile_dict": _IMPLICIT_ASIF_JIT},
    ),
    "docking2d-explicit-optimization": (docking_2d.Docking2dExplicitOptimizationRTA, {}),
    "inspection1v1": (inspection_1v1.Inspection1v1RTA, {}),
    # the Simplex latching of rta/simplex.py:69-91 at jaxsat's default latch time
    "docking3d-latched-switching": (docking_3d.Docking3dExplicitSwitchingRTA, {"latch_time": 5.0}),
}


def build(name: str):
    cls, kw = CLASSES[name]
    return cls(**kw)


def default_error(name: str) -> str:
    """The error of the class with its default settings on one state, or ''."""
    cls, _ = CLASSES[name]
    d, k = (4, 2) if name.startswith("docking2d") else (8, 3) if name == "inspection1v1" else (6, 3)
    try:
        cls().filter_control(np.full(d, 1.0), 1.0, np.zeros(k))
    except Exception as e:  # noqa: BLE001 (reported, not hidden)
        return f"{type(e).__name__}: {str(e).splitlines()[0][:160]}"
    return ""


def filter_one(rta, state, step, u):
    """-> (u, intervening, failed, active constraint names joined by ',')."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = rta.filter_control(state, step, u)
    failed = any("Solver could not find a solution" in str(x.message) for x in w)
    names = getattr(rta, "constraints_causing_intervention", None)
    return out, bool(rta.intervening), failed, ",".join(names or [])


def run_random(inp: dict) -> dict:
    name = str(inp["name"])
    rta = build(name)
    states, u_des, step = inp["states"], inp["u_des"], float(inp["step_size"])
    filter_one(rta, states[0], step, u_des[0])  # compile
    out = np.zeros_like(u_des)
    inter = np.zeros(len(states), bool)
    failed = np.zeros(len(states), bool)
    active = []
    t0 = time.process_time()
    w0 = time.perf_counter()
    for i in range(len(states)):
        out[i], inter[i], failed[i], a = filter_one(rta, states[i], step, u_des[i])
        active.append(a)
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    return {
        "u": out,
        "intervening": inter,
        "failed": failed,
        "active": np.array(active),
        "cpu_s": cpu,
        "wall_s": wall,
        "default_error": default_error(name),
    }


def run_closed_loop(inp: dict) -> dict:
    """The peer's own 3D docking test loop (test/docking_rta/test_docking_rta_3d.py:15-60):
    LQR desired control (Q 0.05 I, R 1000 I) clipped to 1 N, RK45 plant, stop within 1 m."""
    name = str(inp["name"])
    rta = build(name)
    step = float(inp["step_size"])
    A, B = generate_cwh_matrices(M_DEFAULT, N_DEFAULT, mode="3d")
    plant = LinearODEDynamics(A=A, B=B, integration_method="RK45", use_jax=True)
    Q, R = np.eye(6) * 0.05, np.eye(3) * 1000
    X = np.matrix(scipy.linalg.solve_continuous_are(A, B, Q, R))
    K = np.array(-scipy.linalg.inv(R) * (B.T * X))
    x = np.array(inp["x0"], float)
    xs, us, inter, failed = [x], [], [], []
    for _ in range(int(inp["steps"])):
        u_d = np.clip(K @ x, -1, 1)
        u, i, f, _ = filter_one(rta, x, step, u_d)
        x = np.array(plant.step(step, x, u)[0])
        xs.append(x)
        us.append(u)
        inter.append(i)
        failed.append(f)
        if np.linalg.norm(x[:3]) < 1.0:
            break
    return {
        "states": np.array(xs),
        "u": np.array(us),
        "intervening": np.array(inter),
        "failed": np.array(failed),
    }


def run_deputy(inp: dict) -> dict:
    """The peer's deputy-deputy constraints (zoo/cwh/inspection_3d.py:300-474) on joint states
    (N, 12) (own deputy first): values and gradients (ConstraintModule.compute / grad,
    constraint.py:133-189)."""
    states, R, a_max = inp["states"], float(inp["radius"]), float(inp["a_max"])
    col = inspection_3d.ConstraintCWHDeputyCollision(collision_radius=R, a_max=a_max, deputy=1)
    psm = inspection_3d.ConstraintPSMDeputy(
        collision_radius=R, m=M_DEFAULT, n=N_DEFAULT, dt=1, steps=100, deputy=1
    )
    out = {}
    for key, c in (("collision", col), ("psm", psm)):
        out[f"{key}_value"] = np.array([float(c.compute(x, c.params)) for x in states])
        out[f"{key}_grad"] = np.array([np.asarray(c.grad(x, c.params)) for x in states])
    return out


def main(argv):
    mode, src, dst = argv
    inp = dict(np.load(src, allow_pickle=False))
    fn = {"random": run_random, "closed-loop": run_closed_loop, "deputy": run_deputy}[mode]
    np.savez(dst, **fn(inp))


if __name__ == "__main__":
    main(sys.argv[1:])
