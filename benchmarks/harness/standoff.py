"""Closed-loop harness for the RTA: the SPEC Exp-2 standoff on the CW plant, batched.

A state-space nominal controller (e.g. ``jaxsat.controllers.WaypointPD``) flies two deputies
through the chief's keep-out sphere and through each other; ``make_standoff`` returns a
jit(vmap) program over perturbed starts and waypoints with per-run safety and liveness
summaries. Used by the RTA tests and ``benchmarks/rta_throughput.py``; not part of the library.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsat.loop import ClosedLoop, Controller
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


def make_standoff(filt, ctrl, T=HORIZON, plant=None):
    """jit(vmap(run)): (starts (B,2,3), waypoints (B,2,4,3)) -> per-run summary dict.

    Runs through the closed-loop core (``jaxsat.loop.ClosedLoop.step``): the state-space
    controller computes the nominal thrust from the true state, the filter and the plant do
    the rest. Waypoint sequencing: next waypoint within ACCEPT m; a waypoint task times out
    after TIMEOUT s (counted, then skipped). Measured acceleration = velocity difference over
    the tick. Summary: min agent-agent / agent-chief separation and max speed over every step,
    waypoints reached, timeouts, t_done (A,) s when each agent's last waypoint task ended (inf:
    still flying at the horizon), max QP residual, any fault.
    """
    plant = CWPlant(dt=1.0) if plant is None else plant
    loop = ClosedLoop(plant, rta=filt, controller=Controller(f_c=1.0))

    def run(starts, wps):
        A = starts.shape[0]
        ls = loop.init(jnp.concatenate([starts, jnp.zeros_like(starts)], 1), jax.random.PRNGKey(0))
        c0 = dict(
            ls=ls,
            idx=jnp.zeros(A, jnp.int32),
            reached=jnp.zeros(A, jnp.int32),
            timer=jnp.zeros(A),
            timeouts=jnp.zeros(A, jnp.int32),
            t_done=jnp.full(A, jnp.inf),
            sep_aa=jnp.inf,
            sep_c=jnp.inf,
            vmax=0.0,
            res=0.0,
            fault=False,
        )

        def step(c, _):
            goal = wps[jnp.arange(A), jnp.minimum(c["idx"], 3)]
            rel0 = plant.true_state(c["ls"].plant)
            ls, si = loop.step(c["ls"], ctrl(rel0, goal) / loop.controller.f_c)
            rel = si.true
            live = c["idx"] < 4
            hit = live & (jnp.linalg.norm(rel[:, :3] - goal, axis=1) < ACCEPT)
            timer = jnp.where(hit, 0.0, c["timer"] + si.duration)
            tout = live & ~hit & (timer >= TIMEOUT)
            out = dict(
                ls=ls,
                idx=c["idx"] + (hit | tout),
                reached=c["reached"] + hit,
                timer=jnp.where(tout, 0.0, timer),
                timeouts=c["timeouts"] + tout,
                t_done=jnp.where(live & (c["idx"] + (hit | tout) == 4), si.t, c["t_done"]),
                sep_aa=jnp.minimum(c["sep_aa"], jnp.linalg.norm(rel[0, :3] - rel[1, :3])),
                sep_c=jnp.minimum(c["sep_c"], jnp.min(jnp.linalg.norm(rel[:, :3], axis=1))),
                vmax=jnp.maximum(c["vmax"], jnp.max(jnp.linalg.norm(rel[:, 3:], axis=1))),
                res=jnp.maximum(c["res"], jnp.max(si.rta_residual)),
                fault=c["fault"] | jnp.any(si.rta_fault > 0),
            )
            return out, None

        c, _ = jax.lax.scan(step, c0, None, length=T)
        c.pop("ls")
        return c

    return jax.jit(jax.vmap(run))


def perturbed(n_runs, seed=11, delta=DELTA):
    """Starts (B,2,3) and waypoints (B,2,4,3) of the standoff, each moved by U(-delta, delta) m."""
    rng = np.random.default_rng(seed)
    s = START[None] + rng.uniform(-delta, delta, (n_runs, 2, 3))
    w = WPS[None] + rng.uniform(-delta, delta, (n_runs, 2, 4, 3))
    return jnp.asarray(s), jnp.asarray(w)
