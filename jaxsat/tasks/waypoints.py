"""Waypoint sequencing on the closed loop: the HL planner of the paper's experiments.

Per agent: the next waypoint is handed out when the measured position is within the acceptance
radius, or when the current waypoint task times out (a missed target). A finished agent keeps
station at its last waypoint (still an obstacle for the others) and stops accumulating metrics.

    summary, traj = run_task(loop, task, key, num_steps, trajectory=False)   # one run
    summary, traj = run_batch(loop, task, keys, num_steps, trajectory=False)  # runs at once
    summary, traj = run_runs(make, keys, xs, num_steps)  # runs of per-run loops and tasks

``loop`` is a ``jaxsat.loop.ClosedLoop`` with a policy; ``task`` a ``WaypointTask`` (starts,
waypoints, timeout and acceptance radius are data; the waypoint counts are static). Pure and
not jitted: the sweeps call ``run_runs`` (each run its own plant and filter values), the
scenario runner ``run_batch``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxsat.loop import ClosedLoop, tree_where
from jaxsat.tasks.accumulate import init_metrics, metric_summary, update_metrics

__all__ = ["WaypointTask", "task_from_arrays", "run_batch", "run_runs", "run_task"]


@struct.dataclass
class WaypointTask:
    """start (A, 6) Hill states, m and m/s; waypoints (A, W, 3) m (padded); timeout () s per
    waypoint task; acceptance () m; n_waypoints (A,) static per-agent waypoint counts."""

    start: jax.Array
    waypoints: jax.Array
    timeout: jax.Array
    acceptance: jax.Array
    n_waypoints: tuple = struct.field(pytree_node=False, default=())


def task_from_arrays(start, waypoints, n_waypoints, timeout, acceptance, start_velocity=None):
    """A WaypointTask from positions start (A, 3), waypoints (A, W, 3), counts (A,), timeout s,
    acceptance m and optional start velocities (A, 3) m/s (default at rest); numpy leaves."""
    start = np.asarray(start)
    vel = np.zeros_like(start) if start_velocity is None else np.asarray(start_velocity)
    return WaypointTask(
        start=np.concatenate([start, vel.astype(start.dtype)], axis=-1),
        waypoints=np.asarray(waypoints),
        timeout=np.asarray(timeout),
        acceptance=np.asarray(acceptance),
        n_waypoints=tuple(int(v) for v in np.asarray(n_waypoints)),
    )


def _init(loop: ClosedLoop, task: WaypointTask, key):
    ls = loop.init(task.start, key)
    true0 = loop.plant.true_state(ls.plant)
    f = true0.dtype
    A = true0.shape[0]
    zA = jnp.zeros(A, f)
    return {
        "ls": ls,
        "idx": jnp.zeros(A, jnp.int32),
        "wp_time": zA,
        "running": jnp.ones(A, bool),
        "targets": jnp.zeros(A, jnp.int32),
        "finish": zA,
        "metrics": init_metrics(true0),
        "step": jnp.zeros((), jnp.int32),
    }


def _tick(loop: ClosedLoop, task: WaypointTask, c, trajectory: bool):
    running = c["running"]
    A = running.shape[0]
    n_wp = jnp.asarray(task.n_waypoints, jnp.int32)
    wp = task.waypoints[jnp.arange(A), jnp.minimum(c["idx"], n_wp - 1)]
    ls, si = loop.step(c["ls"], loop.act(c["ls"], wp))
    f = si.true.dtype
    err = jnp.linalg.norm(si.meas[:, :3] - wp, axis=-1)
    reached = running & (err < task.acceptance)
    wp_time = c["wp_time"] + si.duration
    timeout = running & ~reached & (wp_time >= task.timeout - 1e-9)
    advance = reached | timeout
    idx = c["idx"] + advance.astype(jnp.int32)
    finished_now = running & (idx >= n_wp)
    t2 = si.t.astype(f)
    nc = {
        "ls": ls,
        "idx": idx,
        "wp_time": jnp.where(advance, 0.0, wp_time),
        "running": running & ~finished_now,
        "targets": c["targets"] + reached.astype(jnp.int32),
        "finish": jnp.where(finished_now, t2, c["finish"]),
        "metrics": update_metrics(c["metrics"], si, running),
        "step": c["step"] + 1,
    }
    out = None
    if trajectory:
        out = {
            "t": t2,
            "true": si.true,
            "speed_envelope": si.envelope.max_speed,
            "obs": si.meas,
            "waypoint": wp,
            "wp_index": c["idx"],
            "reached": reached,
            "nominal": si.nominal,
            "applied": si.applied,
            "rta_active": si.rta_active,
            "intervention": si.intervention,
            "running": running,
        }
    return nc, out


def _summary(c):
    return {
        "targets_reached": c["targets"].sum(),
        "time_s": c["finish"].max(),
        **metric_summary(c["metrics"]),
        "per_agent_targets": c["targets"],
        "per_agent_time_s": c["finish"],
    }


def run_task(loop: ClosedLoop, task: WaypointTask, key, num_steps: int, trajectory: bool = False):
    """One run -> (summary dict of () / (A,) arrays, trajectory dict of (T, ...) or None).

    Without a trajectory the loop stops once every agent has finished (or at num_steps)."""
    c = _init(loop, task, key)
    if trajectory:
        c, traj = jax.lax.scan(lambda c, _: _tick(loop, task, c, True), c, None, length=num_steps)
        return _summary(c), traj
    c = jax.lax.while_loop(
        lambda c: _alive(c, num_steps), lambda c: _tick(loop, task, c, False)[0], c
    )
    return _summary(c), None


def _alive(c, num_steps: int):
    """Whether a run (carry of ``_init``, or a batch of them: leading axes) still ticks: an
    agent is running and the horizon is not reached -> () (or the batch's shape) bool."""
    return jnp.any(c["running"], axis=-1) & (c["step"] < num_steps)


def _trajectory_buffer(c, num_steps: int) -> dict:
    """Zeros for the per-tick records of ``_tick`` (R runs, T = num_steps): floats in the
    plant's dtype, as the loop computes them (built from the carry, so the tick is traced
    once; ``run_batch`` checks the records against it while tracing)."""
    R, A = c["running"].shape
    f = c["finish"].dtype

    def z(*shape, dtype=f):
        return jnp.zeros((R, num_steps, *shape), dtype)

    return {
        "t": z(),
        "true": z(A, 6),
        "speed_envelope": z(A),
        "obs": z(A, 6),
        "waypoint": z(A, 3),
        "wp_index": z(A, dtype=jnp.int32),
        "reached": z(A, dtype=bool),
        "nominal": z(A, 3),
        "applied": z(A, 3),
        "rta_active": z(A),
        "intervention": z(A),
        "running": z(A, dtype=bool),
    }


def run_batch(loop: ClosedLoop, task: WaypointTask, keys, num_steps: int, trajectory: bool = False):
    """Runs of one task, one per key (R,) -> (summary of (R, ...) arrays, trajectory or None).

    The same runs as ``vmap(run_task)``: each run stops once its agents have finished (or at
    num_steps) and keeps its state from then on; the batch stops when every run has. With
    trajectory=True the per-tick arrays are recorded on the way, (R, T, ...) with T =
    num_steps, a finished run's tail repeating its last tick ("running" and "reached" False
    there).
    """
    return run_runs(lambda _: (loop, task), keys, None, num_steps, trajectory)


def run_runs(make, keys, xs, num_steps: int, trajectory: bool = False):
    """Runs whose loop and task are built from per-run data: make(x) -> (ClosedLoop,
    WaypointTask) for each x of xs (a pytree with a leading (R,) axis, or None), one key (R,)
    each -> (summary of (R, ...) arrays, trajectory or None), as ``run_batch``.

    One while loop over the batch with the tick vmapped inside it (not a vmap of per-run
    while loops), so the tick is traced and batched once: the same runs, a shorter trace."""
    in_x = None if xs is None else 0
    c = jax.vmap(lambda k, x: _init(*make(x), k), in_axes=(0, in_x))(keys, xs)
    tick = jax.vmap(lambda c, x: _tick(*make(x), c, trajectory), in_axes=(0, in_x))

    def advance(c):
        live = _alive(c, num_steps)
        nc, out = tick(c, xs)
        return tree_where(live, nc, c), out

    if not trajectory:
        c = jax.lax.while_loop(lambda c: jnp.any(_alive(c, num_steps)), lambda c: advance(c)[0], c)
        return jax.vmap(_summary)(c), None
    buf = _trajectory_buffer(c, num_steps)

    def body(carry):
        c, buf, s = carry
        c, out = advance(c)
        for k, x in out.items():  # at trace time: the buffer is what the tick records
            if (x.shape, x.dtype) != (buf[k].shape[:1] + buf[k].shape[2:], buf[k].dtype):
                raise TypeError(f"trajectory field {k}: tick gives {x.shape} {x.dtype}")
        buf = jax.tree.map(lambda b, x: b.at[:, s].set(x), buf, out)
        return c, buf, s + 1

    c, buf, _ = jax.lax.while_loop(
        lambda carry: jnp.any(_alive(carry[0], num_steps)), body, (c, buf, jnp.zeros((), jnp.int32))
    )
    steps = c["step"]
    last = jnp.minimum(jnp.arange(num_steps)[None, :], jnp.maximum(steps, 1)[:, None] - 1)

    def fill(b):  # a run's ticks after its end repeat its last one
        idx = last.reshape(last.shape + (1,) * (b.ndim - 2))
        return jnp.take_along_axis(b, idx, axis=1)

    traj = jax.tree.map(fill, buf)
    ticked = (jnp.arange(num_steps)[None, :] < steps[:, None])[..., None]  # (R, T, 1)
    traj["running"] = traj["running"] & ticked
    traj["reached"] = traj["reached"] & ticked
    return jax.vmap(_summary)(c), traj
