"""Worst-case search by gradients through the jitted closed loop.

The perturbation factors are data: each is a pytree leaf of the run's (plant, filter, task)
(start offsets move ``task.start``, the waypoint scale multiplies ``task.waypoints``, RTA and
plant numbers are their own fields). The map from factor values to leaves is read from the
sweep's plan: the leaves at the box centre and one step along each factor give an affine map
``leaves(x) = L0 + sum_j J_j (x_j - x0_j)``, checked against the plan at the box's corners and
a random point (a factor that is not affine in its leaves, or that changes the program's
structure inside the box, is refused with its name). ``jax.value_and_grad`` of a smooth
surrogate of the metric then flows through ``run_task`` (``lax.scan`` over the trajectory),
the policy, the RTA filter's QP and the plant.

Surrogates (from the trajectory, over the steps where an agent is still running):
``distance_m`` sum |dr|; ``delta_v`` sum |u|/m dt; ``max_speed`` tau logsumexp(|v| / tau);
``min_separation_m`` / ``min_chief_distance_m`` -tau logsumexp(-d / tau) (soft minimum).
The objective never reads the filter's intervention size (|applied - nominal|, whose gradient
is NaN where the filter leaves the action alone), so ``mean_intervention`` is not searchable.
Waypoint switching (acceptance, timeouts) and
"still running" are piecewise constant in the factors: the gradient is that of the branch
taken (the switch times held fixed, i.e. straight-through), so it ignores the jump when a
perturbation changes the switch step. Adam steps in the unit box, projected by clipping, from
random restarts, tolerate those jumps; the reported worst case is always re-run by the sweep
engine. ``targets_reached``, ``time_s`` and ``rta_active_fraction`` are counts or indicators
with no useful gradient: search refuses them (use ce/mc). A step whose gradient is not
finite leaves that restart in place (counted in the result's ``nonfinite_gradients``).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxsat.activity import doing
from jaxsat.experiment import METRICS, controller_for
from jaxsat.loop import ClosedLoop, as_policy
from jaxsat.sweep.plan import plan
from jaxsat.sweep.program import run_keys
from jaxsat.tasks.waypoints import run_task

__all__ = ["SMOOTH_METRICS", "surrogate", "affine_leaves", "gradient_search"]

SMOOTH_METRICS = (
    "distance_m",
    "delta_v",
    "max_speed",
    "min_separation_m",
    "min_chief_distance_m",
)


def _norm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + 1e-12)


def _softmax(v, tau):
    return tau * jax.nn.logsumexp(v.reshape(-1) / tau)


def surrogate(metric: str, traj: dict, start, mass, tau):
    """A smooth version of `metric` from a ``run_task(..., trajectory=True)`` trajectory."""
    run = traj["running"].astype(traj["true"].dtype)  # (T, A)
    pos = traj["true"][..., :3]
    if metric == "distance_m":
        prev = jnp.concatenate([start[None, :, :3], pos[:-1]], axis=0)
        return jnp.sum(run * _norm(pos - prev))
    if metric == "delta_v":
        dt = jnp.diff(jnp.concatenate([jnp.zeros(1, traj["t"].dtype), traj["t"]]))
        return jnp.sum(run * _norm(traj["applied"]) / mass * dt[:, None])
    if metric == "max_speed":
        return _softmax(jnp.where(run > 0, _norm(traj["true"][..., 3:]), 0.0), tau)
    if metric == "min_chief_distance_m":
        return -_softmax(-_norm(pos), tau)
    if metric == "min_separation_m":
        A = pos.shape[1]
        if A < 2:
            raise ValueError("search: min_separation_m needs at least two agents")
        i, j = np.triu_indices(A, 1)
        return -_softmax(-_norm(pos[:, i] - pos[:, j]), tau)
    raise ValueError(
        f"search: no smooth surrogate for {metric!r}; searchable metrics: "
        f"{', '.join(SMOOTH_METRICS)}"
    )


def affine_leaves(cfg, lo: np.ndarray, hi: np.ndarray, seed: int = 0):
    """(treedef, L0 leaves, J per leaf (d, ...) or None, x0, num_steps, plant0) of the box."""

    d = len(lo)
    x0 = 0.5 * (lo + hi)
    h = 0.25 * (hi - lo)
    rng = np.random.default_rng(seed)
    probe = [x0] + [x0 + h * np.eye(d)[j] for j in range(d)] + [lo, hi, rng.uniform(lo, hi)]
    X = np.stack(probe)
    groups = plan(cfg.sweep_design(len(X)), cfg.points(X))
    if len(groups) != 1:
        raise ValueError(
            "search: the perturbation box spans programs of different structure (a factor "
            f"such as latency or jitter changes a loop count inside it: {cfg.factor_names}); "
            "narrow the box"
        )
    g = groups[0]
    trees = [g.run(i) for i in range(len(X))]
    treedef = jax.tree.structure(trees[0])
    L = [[np.asarray(v) for v in jax.tree.leaves(t)] for t in trees]
    L0 = L[0]
    J = []
    for k, l0 in enumerate(L0):
        cols = [(L[1 + j][k] - l0) / h[j] for j in range(d)]
        if all(np.array_equal(L[1 + j][k], l0) for j in range(d)):
            J.append(None)
            continue
        if not np.issubdtype(l0.dtype, np.floating):
            raise ValueError("search: a perturbation changes an integer leaf; not searchable")
        J.append(np.stack(cols).astype(l0.dtype))
    for i in range(1 + d, len(X)):  # the map must be affine: check it at the probes
        for k, l0 in enumerate(L0):
            pred = l0 if J[k] is None else l0 + np.tensordot(X[i] - x0, J[k], axes=1)
            if not np.allclose(L[i][k], pred, rtol=1e-9, atol=1e-9 * (1 + np.abs(pred).max())):
                raise ValueError(
                    f"search: the run's parameters are not affine in the factors "
                    f"{cfg.factor_names} (a derived quantity); use random search / ce"
                )
    return treedef, L0, J, x0, g.num_steps, trees[0][0]


@dataclasses.dataclass(frozen=True)
class GradSpec:
    """The static part of the gradient program (the metric is data: one compile serves all)."""

    treedef: Any
    num_steps: int


@functools.partial(jax.jit, static_argnames=("spec",))
def _grad_step(spec: GradSpec, data: tuple, u):
    """vmap over restarts of value_and_grad(weight . surrogates) w.r.t. u in the unit box;
    data = (policy, controller, L0, J, x0, lo, hi, tau, weight, keys); weight
    (len(SMOOTH_METRICS),) picks the metric and its sign. Returns the objective, every metric
    of the run's summary (METRICS order) and the gradient."""
    policy, controller, L0, J, x0, lo, hi, tau, weight, keys = data

    def obj(u, key):
        x = lo + u * (hi - lo)
        leaves = [
            l0 if j is None else l0 + jnp.tensordot(x - x0, j, axes=1)
            for l0, j in zip(L0, J, strict=True)
        ]
        plant, rta, task = jax.tree.unflatten(spec.treedef, leaves)
        loop = ClosedLoop(plant, policy=policy, rta=rta, controller=controller)
        summ, traj = run_task(loop, task, key, spec.num_steps, trajectory=True)
        A = traj["true"].shape[1]
        sur = jnp.stack(
            [
                surrogate(m, traj, task.start, plant.mass, tau)
                if (m != "min_separation_m" or A > 1)
                else jnp.zeros((), traj["true"].dtype)
                for m in SMOOTH_METRICS
            ]
        )
        mets = jnp.stack([jnp.asarray(summ[m], traj["true"].dtype) for m in METRICS])
        return jnp.dot(weight, sur), mets

    (val, mets), g = jax.vmap(jax.value_and_grad(obj, has_aux=True))(u, keys)
    return val, mets, g


def gradient_search(cfg, policy, lo, hi, *, restarts: int, steps: int, log=None) -> dict:
    """Adam ascent (optax) from `restarts` random points, `steps` gradient runs each."""

    o = cfg.search_opts
    c = cfg.event.clauses[0]
    tau = o["temperature"] or 0.005 * max(abs(c.threshold), 1.0)
    treedef, L0, J, x0, num_steps, plant0 = affine_leaves(cfg, lo, hi, cfg.seed)
    controller = controller_for(policy, plant0)
    sign = 1.0 if c.upper else -1.0
    spec = GradSpec(treedef, num_steps)
    weight = jnp.asarray([sign if m == c.metric else 0.0 for m in SMOOTH_METRICS])
    mi = METRICS.index(c.metric)
    rng = np.random.default_rng([cfg.seed, 16, 4])
    u = rng.uniform(size=(restarts, len(lo)))
    keys = jnp.asarray(run_keys(cfg.level_seed(99), np.arange(restarts)))
    bounds = (jnp.asarray(x0), jnp.asarray(lo), jnp.asarray(hi))
    args = (as_policy(policy), controller, L0, J, *bounds, tau, weight, keys)
    opt = optax.adam(float(o["lr"]), b1=0.9, b2=0.999, eps=1e-8)  # elementwise: per restart
    opt_state = opt.init(jnp.asarray(u))
    best_u, best_m = u.copy(), np.full(restarts, -np.inf)
    trace = []
    nonfinite = 0
    for k in range(steps):
        what = f"search step {k + 1}/{steps}" + ("" if k else ": compiling the gradient program")
        with doing(what):
            _, mets, g = _grad_step(spec, args, jnp.asarray(u))
            metric, g = np.asarray(mets, np.float64)[:, mi], np.asarray(g, np.float64)
        bad = ~np.all(np.isfinite(g), axis=1)
        nonfinite += int(bad.sum())
        g = np.where(bad[:, None], 0.0, g)
        better = sign * metric > best_m
        best_m = np.where(better, sign * metric, best_m)
        best_u[better] = u[better]
        trace.append(float(sign * best_m.max()))
        step, opt_state = opt.update(jnp.asarray(-g), opt_state)  # ascent: minimise -metric
        u = np.clip(u + np.asarray(step, np.float64), 0.0, 1.0)
        if log is not None and (k % 10 == 0 or k == steps - 1):
            log(f"search step {k + 1}/{steps}: worst {c.metric} so far {trace[-1]:.6g}")
    return {
        "best_x": lo + best_u * (hi - lo),
        "runs": restarts * steps,
        "temperature": float(tau),
        "trace": trace,
        "nonfinite_gradients": nonfinite,
    }
