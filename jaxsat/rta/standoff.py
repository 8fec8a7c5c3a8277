"""Closed-loop harness for the RTA: the SPEC Exp-2 standoff on the CW plant, batched.

A state-space nominal controller (e.g. ``jaxsat.controllers.WaypointPD``) flies two deputies
through the chief's keep-out sphere and through each other; ``make_standoff`` returns a
jit(vmap) program over perturbed starts and waypoints with per-run safety and liveness
summaries. Used by the RTA tests and ``benchmarks/rta_throughput.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.plants import CWPlant

__all__ = [
    "START",
    "WPS",
    "ACCEPT",
    "TIMEOUT",
    "HORIZON",
    "N_RUNS",
    "DELTA",
    "make_standoff",
    "perturbed",
]

START = np.array([[-200.0, 0, 0], [0, -200.0, 0]])
WPS = np.array(
    [
        [[300.0, 0, 0], [-300, 0, 0], [300, 0, 0], [-300, 0, 0]],
        [[0, 300.0, 0], [0, -300, 0], [0, 300, 0], [0, -300, 0]],
    ]
)
ACCEPT, TIMEOUT, HORIZON, N_RUNS, DELTA = 15.0, 500.0, 1000, 1000, 10.0


def make_standoff(filt, ctrl, T=HORIZON, plant=CWPlant(dt=1.0)):
    """jit(vmap(run)): (starts (B,2,3), waypoints (B,2,4,3)) -> per-run summary dict.

    Waypoint sequencing: next waypoint within ACCEPT m; a waypoint task times out after
    TIMEOUT s (counted, then skipped). Measured acceleration = velocity difference / dt.
    Summary: min agent-agent / agent-chief separation and max speed over every step,
    waypoints reached, timeouts, t_done (A,) s when each agent's last waypoint task ended
    (inf: still flying at the horizon), max QP residual, any fault.
    """
    Phi, Gam = plant.matrices

    def run(starts, wps):
        A = starts.shape[0]
        c0 = dict(
            rel=jnp.concatenate([starts, jnp.zeros_like(starts)], 1),
            acc=jnp.zeros((A, 3)),
            idx=jnp.zeros(A, jnp.int32),
            reached=jnp.zeros(A, jnp.int32),
            timer=jnp.zeros(A),
            timeouts=jnp.zeros(A, jnp.int32),
            t_done=jnp.full(A, jnp.inf),
            t=0.0,
            sep_aa=jnp.inf,
            sep_c=jnp.inf,
            vmax=0.0,
            res=0.0,
            fault=False,
        )

        def step(c, _):
            goal = wps[jnp.arange(A), jnp.minimum(c["idx"], 3)]
            nom = ctrl(c["rel"], goal)
            if filt is None:
                u = nom
            else:
                u, info = filt(c["rel"], c["acc"], nom, plant.n)
            rel = c["rel"] @ Phi.T + u @ Gam.T
            live = c["idx"] < 4
            hit = live & (jnp.linalg.norm(rel[:, :3] - goal, axis=1) < ACCEPT)
            timer = jnp.where(hit, 0.0, c["timer"] + plant.dt)
            tout = live & ~hit & (timer >= TIMEOUT)
            out = dict(
                rel=rel,
                acc=(rel[:, 3:] - c["rel"][:, 3:]) / plant.dt,
                idx=c["idx"] + (hit | tout),
                reached=c["reached"] + hit,
                timer=jnp.where(tout, 0.0, timer),
                timeouts=c["timeouts"] + tout,
                t_done=jnp.where(
                    live & (c["idx"] + (hit | tout) == 4), c["t"] + plant.dt, c["t_done"]
                ),
                t=c["t"] + plant.dt,
                sep_aa=jnp.minimum(c["sep_aa"], jnp.linalg.norm(rel[0, :3] - rel[1, :3])),
                sep_c=jnp.minimum(c["sep_c"], jnp.min(jnp.linalg.norm(rel[:, :3], axis=1))),
                vmax=jnp.maximum(c["vmax"], jnp.max(jnp.linalg.norm(rel[:, 3:], axis=1))),
                res=c["res"] if filt is None else jnp.maximum(c["res"], jnp.max(info.residual)),
                fault=c["fault"] if filt is None else c["fault"] | jnp.any(info.fault),
            )
            return out, None

        c, _ = jax.lax.scan(step, c0, None, length=T)
        return c

    return jax.jit(jax.vmap(run))


def perturbed(n_runs, seed=11, delta=DELTA):
    """Starts (B,2,3) and waypoints (B,2,4,3) of the standoff, each moved by U(-delta, delta) m."""
    rng = np.random.default_rng(seed)
    s = START[None] + rng.uniform(-delta, delta, (n_runs, 2, 3))
    w = WPS[None] + rng.uniform(-delta, delta, (n_runs, 2, 4, 3))
    return jnp.asarray(s), jnp.asarray(w)
