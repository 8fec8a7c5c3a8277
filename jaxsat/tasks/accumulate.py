"""The one StepInfo -> metrics accumulator of every task driver (waypoints, inspection).

    m = init_metrics(true0 (A, 6))
    m = update_metrics(m, si, active (A,) bool, watch () bool)   # every tick
    out = metric_summary(m)                                      # per-run metrics

Sums (path length, delta-v, RTA activity and intervention, agent-steps) and the peak speed
count the ``active`` agents only; the separations (``min_sep`` between agents, ``min_chief``
to the chief) are taken over every agent while ``watch`` is true (an agent that has finished
its task still flies, and can still be hit). Extremes come from the plant's between-tick
envelope (``Plant.envelope``); ``max_speed_tick`` is the peak at tick ends. The certified
extremes (``*_certified*``) accumulate the envelope's continuous-time bounds the same way:
certified minima <= the sampled ones, certified peak >= the sampled one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsat.loop import StepInfo
from jaxsat.plants.base import pairwise_min

__all__ = ["init_metrics", "metric_summary", "step_path_length", "update_metrics"]


def step_path_length(si: StepInfo) -> jax.Array:
    """Straight-line length of each agent's step between tick ends (A,), m."""
    return jnp.linalg.norm(si.true[..., :3] - si.true_prev[..., :3], axis=-1)


def init_metrics(true0: jax.Array) -> dict:
    """Accumulators for agents at true Hill states true0 (A, 6) (dtype of true0)."""
    f = true0.dtype
    zA = jnp.zeros(true0.shape[0], f)
    return {
        "distance": zA,
        "delta_v": zA,
        "max_speed": jnp.zeros((), f),
        "max_speed_tick": jnp.zeros((), f),
        "min_sep": pairwise_min(true0[:, :3]),
        "min_chief": jnp.linalg.norm(true0[:, :3], axis=-1).min(),
        "max_speed_cert": jnp.zeros((), f),
        "min_sep_cert": pairwise_min(true0[:, :3]),
        "min_chief_cert": jnp.linalg.norm(true0[:, :3], axis=-1).min(),
        "rta_active": zA,
        "intervention": zA,
        "agent_steps": zA,
    }


def update_metrics(m: dict, si: StepInfo, active: jax.Array, watch=True) -> dict:
    """Accumulators after one tick (StepInfo si) of the agents `active` (A,) bool; the
    separations only while `watch` () bool."""
    f = si.true.dtype
    a = active.astype(f)
    env = si.envelope
    tick_speed = jnp.linalg.norm(si.true[:, 3:], axis=-1)
    return {
        "distance": m["distance"] + a * step_path_length(si),
        "delta_v": m["delta_v"] + a * si.delta_v,
        "max_speed": jnp.maximum(m["max_speed"], jnp.max(jnp.where(active, env.max_speed, 0))),
        "max_speed_tick": jnp.maximum(
            m["max_speed_tick"], jnp.max(jnp.where(active, tick_speed, 0))
        ),
        "min_sep": jnp.where(watch, jnp.minimum(m["min_sep"], env.min_sep), m["min_sep"]),
        "min_chief": jnp.where(
            watch, jnp.minimum(m["min_chief"], env.min_chief.min()), m["min_chief"]
        ),
        "max_speed_cert": jnp.maximum(
            m["max_speed_cert"], jnp.max(jnp.where(active, env.max_speed_cert, 0))
        ),
        "min_sep_cert": jnp.where(
            watch, jnp.minimum(m["min_sep_cert"], env.min_sep_cert), m["min_sep_cert"]
        ),
        "min_chief_cert": jnp.where(
            watch, jnp.minimum(m["min_chief_cert"], env.min_chief_cert.min()), m["min_chief_cert"]
        ),
        "rta_active": m["rta_active"] + a * si.rta_active,
        "intervention": m["intervention"] + a * si.intervention,
        "agent_steps": m["agent_steps"] + a,
    }


def metric_summary(m: dict) -> dict:
    """The per-run metrics of the accumulators: totals, extremes and the RTA's per-agent-step
    activity and mean intervention, plus per-agent distance and delta-v."""
    steps = jnp.maximum(m["agent_steps"].sum(), 1.0)
    return {
        "distance_m": m["distance"].sum(),
        "delta_v": m["delta_v"].sum(),
        "min_separation_m": m["min_sep"],
        "min_chief_distance_m": m["min_chief"],
        "max_speed": m["max_speed"],
        "max_speed_tick": m["max_speed_tick"],
        "min_separation_certified_m": m["min_sep_cert"],
        "min_chief_distance_certified_m": m["min_chief_cert"],
        "max_speed_certified": m["max_speed_cert"],
        "rta_active_fraction": m["rta_active"].sum() / steps,
        "mean_intervention": m["intervention"].sum() / steps,
        "per_agent_distance_m": m["distance"],
        "per_agent_delta_v": m["delta_v"],
    }
