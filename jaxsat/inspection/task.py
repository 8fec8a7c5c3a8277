"""Hierarchical multi-agent inspection on the closed loop (SPEC section 9; Lei22 / Lei25).

A high-level (HL) planner hands each deputy its next inspection point; the low-level (LL)
policy flies it there through the RTA filter and the plant (``jaxsat.loop.ClosedLoop``).
Parameters, graph and geometry: ``jaxsat.inspection.geometry``.

- **Coverage**: a point is inspected when any deputy's true position comes within
  ``acceptance`` m of it (at a tick end); the first such deputy is its owner.
- **Decisions**: an agent without a target asks the planner for one, at the start, when its
  target is inspected (by itself or another agent), or when its waypoint task times out
  (``waypoint_timeout`` s). Agents decide one after another within a tick, so each sees the
  others' fresh targets. A point is *valid* for an agent when it is not inspected, no other
  agent targets it and (in a team) it is not the point the agent last timed out on, which
  goes to another agent; an agent with no valid point holds its position (idle time) until
  one frees up. The episode ends at full coverage or at ``horizon`` s.

    summary, extras = run_batch(loop, planner, params, keys, num_steps)   # (R,) per run

The runner is batch-level: the LL ticks of every run are one ``vmap``; decisions are rare, so
each round of the decision phase gathers at most ``width`` runs that need one, calls the
planner on those only and scatters the choices back (rounds repeat until no run needs a
decision). A planner is any pytree with ``__call__(view, key) -> (point index, record)``
(``jaxsat.inspection.planners``); ``record`` is what a trainer keeps of the decision (or None).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsat.inspection.geometry import InspectionParams, PlannerView, draw_geometry
from jaxsat.loop import ClosedLoop
from jaxsat.tasks.accumulate import init_metrics, metric_summary, update_metrics

__all__ = ["InspectionParams", "run_batch", "summary", "SUMMARY_METRICS"]

#: Per-run summary metrics of an inspection run (besides the per-agent and per-point arrays).
SUMMARY_METRICS = (
    "coverage",
    "coverage_time_s",
    "distance_m",
    "delta_v",
    "min_separation_m",
    "min_chief_distance_m",
    "max_speed",
    "min_separation_certified_m",
    "min_chief_distance_certified_m",
    "max_speed_certified",
    "rta_active_fraction",
    "mean_intervention",
    "idle_time_s",
    "decisions",
    "timeouts",
)


def _valid(covered, target, k, banned=None):
    """Points valid for agent k (P,): not covered, not targeted by another agent, and (with
    more than one agent) not the point agent k last timed out on (banned (A,), -1: none)."""
    P, A = covered.shape[0], target.shape[0]
    others = jnp.where(jnp.arange(A) == k, -1, target)
    targeted = jnp.zeros(P, bool).at[jnp.where(others >= 0, others, P)].set(True, mode="drop")
    ok = ~covered & ~targeted
    if banned is not None and A > 1:
        ok = ok & (jnp.arange(P) != banned[k])
    return ok


def _goal(target, hold, points):
    return jnp.where((target >= 0)[:, None], points[jnp.maximum(target, 0)], hold)


def _needs(c):
    """(A,) agents of one run that need a decision now (in agent order)."""
    A = c["target"].shape[0]
    valid = jax.vmap(lambda k: _valid(c["covered"], c["target"], k, c["banned"]))(jnp.arange(A))
    return (c["target"] < 0) & valid.any(-1) & ~c["done"]


def _view(c, geo, k, horizon):
    points, adj = geo
    meas = c["meas"]
    return PlannerView(
        agent=k,
        pos=meas[:, :3],
        vel=meas[:, 3:],
        target=c["target"],
        goal=_goal(c["target"], c["hold"], points),
        covered=c["covered"],
        valid=_valid(c["covered"], c["target"], k, c["banned"]),
        points=points,
        adjacency=adj,
        t=c["t"],
        horizon=jnp.asarray(horizon, c["t"].dtype),
    )


_DECISION_KEYS = ("meas", "target", "hold", "covered", "t", "done", "banned")


def _decide(planner, params, geo, c, buf, key, width):
    """The decision phase over a batch (R runs): rounds of at most `width` runs, each run's
    first agent in need per round, until no run needs one -> (carry, record buffer)."""
    R = c["target"].shape[0]
    width = min(width, R)
    prio = R - jnp.arange(R)  # lowest run index first

    def cond(s):
        return jax.vmap(_needs)(s[0]).any()

    def body(s):
        c, buf, r = s
        need = jax.vmap(_needs)(c)  # (R, A)
        run_need = need.any(-1)
        agent = jnp.argmax(need, axis=-1).astype(jnp.int32)
        _, idx = jax.lax.top_k(jnp.where(run_need, prio, 0), width)
        ok = run_need[idx]
        sub = {k: c[k][idx] for k in _DECISION_KEYS}
        sgeo = jax.tree.map(lambda x: x[idx], geo)
        keys = jax.random.split(jax.random.fold_in(key, r), width)

        def one(cs, g, k, kk):
            view = _view(cs, g, k, params.horizon)
            j, rec = planner(view, kk)
            return jnp.where(view.valid[j], j, jnp.argmax(view.valid)).astype(jnp.int32), rec

        j, rec = jax.vmap(one)(sub, sgeo, agent[idx], keys)
        rows = jnp.where(ok, idx, R)  # R: out of range, dropped
        cols = agent[idx]
        c = {
            **c,
            "target": c["target"].at[rows, cols].set(j, mode="drop"),
            "wp_time": c["wp_time"].at[rows, cols].set(0.0, mode="drop"),
            "banned": c["banned"].at[rows, cols].set(-1, mode="drop"),
            "decisions": c["decisions"].at[rows].add(1, mode="drop"),
        }
        if buf is not None:
            buf = _record(buf, rows, cols, rec, c["t"][idx])
        return c, buf, r + 1

    c, buf, _ = jax.lax.while_loop(cond, body, (c, buf, jnp.zeros((), jnp.int32)))
    return c, buf


def _record(buf, rows, cols, rec, t):
    """Append decisions (rows: run or R to drop) at each run's next free slot."""
    R, D = buf["t"].shape
    cnt = buf["count"][jnp.minimum(rows, R - 1)]
    put = (rows < R) & (cnt < D)
    r2 = jnp.where(put, rows, R)
    return {
        "rec": jax.tree.map(lambda s, x: s.at[r2, cnt].set(x, mode="drop"), buf["rec"], rec),
        "t": buf["t"].at[r2, cnt].set(t, mode="drop"),
        "agent": buf["agent"].at[r2, cnt].set(cols, mode="drop"),
        "valid": buf["valid"].at[r2, cnt].set(True, mode="drop"),
        "count": buf["count"].at[r2].add(1, mode="drop"),
        "overflow": buf["overflow"].at[jnp.where((rows < R) & ~put, rows, R)].add(1, mode="drop"),
    }


def _init(loop: ClosedLoop, params: InspectionParams, start, key):
    ls = loop.init(start, key)
    true0 = loop.plant.true_state(ls.plant)
    f = true0.dtype
    A, P = true0.shape[0], params.n_points
    zA = jnp.zeros(A, f)
    return {
        "ls": ls,
        "meas": loop.observe(ls),
        "t": jnp.zeros((), f),
        "target": -jnp.ones(A, jnp.int32),
        "banned": -jnp.ones(A, jnp.int32),
        "hold": true0[:, :3],
        "wp_time": zA,
        "covered": jnp.zeros(P, bool),
        "owner": -jnp.ones(P, jnp.int32),
        "cover_t": jnp.full(P, jnp.inf, f),
        "done": jnp.zeros((), bool),
        "t_full": jnp.asarray(params.horizon, f),
        "metrics": init_metrics(true0),
        "idle": zA,
        "decisions": jnp.zeros((), jnp.int32),
        "timeouts": jnp.zeros((), jnp.int32),
        "step": jnp.zeros((), jnp.int32),
    }


def _tick(loop: ClosedLoop, params: InspectionParams, geo, c):
    """One control period of every agent of one run toward its goal; coverage and task
    bookkeeping (a finished run keeps stepping in a batch but accumulates nothing)."""
    points = geo[0]
    goal = _goal(c["target"], c["hold"], points)
    ls, si = loop.step(c["ls"], loop.act(c["ls"], goal))
    f = si.true.dtype
    run = ~c["done"]
    run_f = run.astype(f)
    A = si.true.shape[0]
    pos = si.true[:, :3]
    t2 = si.t.astype(f)
    d = jnp.linalg.norm(pos[:, None] - points[None].astype(f), axis=-1)  # (A, P)
    near = d < params.acceptance
    newly = near.any(0) & ~c["covered"] & run
    covered = c["covered"] | newly
    owner = jnp.where(newly, jnp.argmin(jnp.where(near, d, jnp.inf), axis=0), c["owner"])
    tgt = c["target"]
    has = tgt >= 0
    wp_time = c["wp_time"] + jnp.where(has, si.duration, 0.0)
    reached = has & covered[jnp.maximum(tgt, 0)]
    timeout = has & ~reached & (wp_time >= params.waypoint_timeout - 1e-9) & run
    release = reached | timeout
    full = covered.all()
    nc = {
        **c,
        "ls": ls,
        "meas": si.meas,
        "t": jnp.where(run, t2, c["t"]),
        "target": jnp.where(release, -1, tgt),
        "banned": jnp.where(timeout, tgt, c["banned"]),
        "hold": jnp.where(release[:, None], pos, c["hold"]),
        "wp_time": jnp.where(release, 0.0, wp_time),
        "covered": covered,
        "owner": owner.astype(jnp.int32),
        "cover_t": jnp.where(newly, t2, c["cover_t"]),
        "done": c["done"] | full | (t2 >= params.horizon - 1e-9),
        "t_full": jnp.where(run & full, t2, c["t_full"]),
        "metrics": update_metrics(c["metrics"], si, jnp.broadcast_to(run, (A,)), run),
        "idle": c["idle"] + run_f * jnp.where(has, 0.0, si.duration),
        "timeouts": c["timeouts"] + timeout.sum().astype(jnp.int32),
        "step": c["step"] + run.astype(jnp.int32),
    }
    return nc, si


def summary(c) -> dict:
    """Per-run metrics of a finished carry (SUMMARY_METRICS plus per-agent / per-point)."""
    A = c["idle"].shape[0]
    owned = (c["owner"][None, :] == jnp.arange(A)[:, None]).sum(axis=1)
    m = metric_summary(c["metrics"])
    del m["max_speed_tick"]
    return {
        "coverage": c["covered"].mean(),
        "coverage_time_s": c["t_full"],
        **m,
        "idle_time_s": c["idle"].mean(),
        "decisions": c["decisions"],
        "timeouts": c["timeouts"],
        "per_agent_targets": owned,
        "per_agent_idle_s": c["idle"],
        "point_owner": c["owner"],
        "point_time_s": c["cover_t"],
        "ticks": c["step"],
    }


def _record_init(planner, params, geo, c, R, D):
    """An empty record buffer (R, D, ...) shaped like the planner's record."""
    c0 = jax.tree.map(lambda x: x[0], {k: c[k] for k in _DECISION_KEYS})
    g0 = jax.tree.map(lambda x: x[0], geo)
    _, rec = jax.eval_shape(
        lambda: planner(_view(c0, g0, jnp.int32(0), params.horizon), jax.random.PRNGKey(0))
    )
    return {
        "rec": jax.tree.map(lambda s: jnp.zeros((R, D) + s.shape, s.dtype), rec),
        "t": jnp.zeros((R, D), c["t"].dtype),
        "agent": jnp.zeros((R, D), jnp.int32),
        "valid": jnp.zeros((R, D), bool),
        "count": jnp.zeros(R, jnp.int32),
        "overflow": jnp.zeros(R, jnp.int32),
    }


def run_batch(
    loop: ClosedLoop,
    planner,
    params: InspectionParams,
    keys,
    num_steps: int,
    *,
    trajectory: bool = False,
    record: bool = False,
    width: int = 8,
):
    """Inspection episodes, one per key (R, 2) -> (summary of (R, ...) arrays, extras).

    extras: with ``trajectory`` a dict of (R, num_steps, ...) arrays (t, true states, targets,
    coverage count, RTA activity, done) plus the geometry (points, adjacency, start); with
    ``record`` the planner's decision records (R, D, ...) with their times, agents, a valid
    flag and counts, and each episode's end time ``t_end`` (R,); else None. Without a
    trajectory the loop stops when every run is done (or at num_steps ticks)."""
    R = keys.shape[0]
    f = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    sub = jax.vmap(lambda k: jax.random.split(k, 3))(keys)
    points, adj, start = jax.vmap(lambda k: draw_geometry(params, k, f))(sub[:, 0])
    geo = (points, adj)
    c = jax.vmap(lambda s, k: _init(loop, params, s, k))(start, sub[:, 1])
    k_plan = sub[0, 2]
    buf = _record_init(planner, params, geo, c, R, params.decision_slots) if record else None
    c, buf = _decide(planner, params, geo, c, buf, jax.random.fold_in(k_plan, 0), width)
    tick = jax.vmap(lambda g, cc: _tick(loop, params, g, cc))

    def body(state):
        c, buf, i = state
        c, si = tick(geo, c)
        c, buf = _decide(planner, params, geo, c, buf, jax.random.fold_in(k_plan, i + 1), width)
        return (c, buf, i + 1), si

    i0 = jnp.zeros((), jnp.int32)
    if trajectory:

        def scan_body(state, _):
            (c, buf, i), si = body(state)
            out = {
                "t": c["t"],
                "true": si.true,
                "target": c["target"],
                "covered": c["covered"].sum(-1),
                "rta_active": si.rta_active,
                "done": c["done"],
            }
            return (c, buf, i), out

        (c, buf, _), traj = jax.lax.scan(scan_body, (c, buf, i0), None, length=num_steps)
        traj = {k: jnp.swapaxes(v, 0, 1) for k, v in traj.items()}
        return summary_batch(c), {**traj, "points": points, "adjacency": adj, "start": start}
    c, buf, _ = jax.lax.while_loop(
        lambda s: ~s[0]["done"].all() & (s[2] < num_steps), lambda s: body(s)[0], (c, buf, i0)
    )
    if record:
        return summary_batch(c), {**buf, "t_end": c["t"]}
    return summary_batch(c), None


def summary_batch(c) -> dict:
    """``summary`` of every run of a batch."""
    return jax.vmap(summary)(c)
