"""High-level inspection planners: greedy, assignment (Hungarian) and the trained PPO policy.

Every planner is a ``jaxsat.params.config`` pytree called as ``planner(view, key) -> (point
index, record)`` for the agent ``view.agent`` (``jaxsat.inspection.task.PlannerView``); the
index must be a valid point (the task falls back to the first valid one otherwise).

- ``GreedyPlanner``: the nearest valid point by the travel-cost estimate.
- ``AssignPlanner``: a minimum-cost assignment of every agent to a distinct valid point
  (``jaxsat.inspection.assignment``, the Hungarian method); the deciding agent is costed from its
  position, every other agent from where it is heading (its target: its next decision starts
  there), so a point that suits another agent's next leg better is left to it.
- ``PPOPlanner``: a pointer network over per-point features (``point_features``): a shared MLP
  scores each point, invalid points are masked; ``sample`` draws from the softmax (training),
  else the best point. Its record (features, mask, action, log-prob, value) is what the PPO
  trainer (``jaxsat.training.hl_ppo``) learns from.

Travel-cost estimate (m): the straight-line distance plus a detour where the straight segment
passes within ``keep_out`` m of the chief: 2 x (keep_out - closest approach).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsat.inspection.assignment import linear_assignment
from jaxsat.params import config
from jaxsat.validation import check_positive

__all__ = [
    "PLANNER_NAMES",
    "GreedyPlanner",
    "AssignPlanner",
    "PPOPlanner",
    "travel_cost",
    "point_features",
    "N_FEATURES",
    "FEATURE_SCALE",
    "mlp_apply",
    "network_apply",
]

PLANNER_NAMES = ("greedy", "assign", "ppo")
#: Length scale of the PPO planner's features, m.
FEATURE_SCALE = 300.0
#: A forbidden assignment's cost (finite, far above any travel cost).
_BIG = 1e7


def travel_cost(a: jax.Array, b: jax.Array, keep_out) -> jax.Array:
    """Travel-cost estimate a (..., 3) -> b (..., 3), m (module docstring)."""
    seg = b - a
    L2 = jnp.maximum((seg * seg).sum(-1), 1e-12)
    s = jnp.clip(-(a * seg).sum(-1) / L2, 0.0, 1.0)
    closest = jnp.linalg.norm(a + s[..., None] * seg, axis=-1)
    return jnp.sqrt(L2) + 2.0 * jnp.maximum(keep_out - closest, 0.0)


@config
class GreedyPlanner:
    """Nearest valid point (travel-cost estimate; keep_out m around the chief)."""

    keep_out: float = 60.0

    def __post_init__(self):
        check_positive("GreedyPlanner", "keep_out", self.keep_out, allow_zero=True)

    def __call__(self, view, key):
        pos = view.pos[view.agent]
        cost = travel_cost(pos[None], view.points.astype(pos.dtype), self.keep_out)
        return jnp.argmin(jnp.where(view.valid, cost, jnp.inf)).astype(jnp.int32), None


@config
class AssignPlanner:
    """Hungarian assignment of all agents to distinct valid points (module docstring)."""

    keep_out: float = 60.0

    def __post_init__(self):
        check_positive("AssignPlanner", "keep_out", self.keep_out, allow_zero=True)

    def __call__(self, view, key):
        A = view.pos.shape[0]
        me = jnp.arange(A) == view.agent
        src = jnp.where(me[:, None], view.pos, view.goal)  # (A, 3)
        pts = view.points.astype(src.dtype)
        cost = travel_cost(src[:, None], pts[None], self.keep_out)  # (A, P)
        cost = jnp.where(view.valid[None], cost, _BIG)
        col = linear_assignment(cost)
        mine = col[view.agent]
        greedy = jnp.argmin(jnp.where(view.valid, cost[view.agent], jnp.inf))
        return jnp.where(view.valid[mine], mine, greedy).astype(jnp.int32), None


N_FEATURES = 12


def point_features(view, keep_out: float = 60.0) -> jax.Array:
    """Per-point features (P, N_FEATURES) float32 for the deciding agent (lengths / 300 m):
    0 its travel cost to the point; 1 the least travel cost from another agent's goal
    (3 when alone); 2 their difference (1 - 0); 3 the point's uninspected neighbours / 4;
    4 the distance to the nearest other valid point; 5 the mean distance to the uninspected
    points; 6 the straight segment's closest approach to the chief; 7 valid; 8 coverage
    fraction; 9 time / horizon; 10 valid points / P; 11 the point's distance from the chief."""
    f = jnp.float32
    k = view.agent
    A, P = view.pos.shape[0], view.points.shape[0]
    pts = view.points.astype(f)
    pos = view.pos.astype(f)
    goal = view.goal.astype(f)
    S = FEATURE_SCALE
    mine = travel_cost(pos[k][None], pts, keep_out) / S
    other = travel_cost(goal[:, None], pts[None], keep_out) / S  # (A, P)
    other = jnp.where((jnp.arange(A) != k)[:, None], other, 3.0).min(axis=0)
    other = jnp.minimum(other, 3.0)
    unins = ~view.covered
    nb = (view.adjacency & unins[None]).sum(-1).astype(f) / 4.0
    dpp = jnp.linalg.norm(pts[:, None] - pts[None], axis=-1) / S
    nearest = jnp.where(view.valid[None] & ~jnp.eye(P, dtype=bool), dpp, 3.0).min(-1)
    nu = jnp.maximum(unins.sum(), 1).astype(f)
    mean_d = jnp.where(unins[None], dpp, 0.0).sum(-1) / nu
    seg = pts - pos[k]
    s = jnp.clip(-(pos[k] * seg).sum(-1) / jnp.maximum((seg * seg).sum(-1), 1e-6), 0.0, 1.0)
    closest = jnp.linalg.norm(pos[k] + s[:, None] * seg, axis=-1) / S
    ones = jnp.ones(P, f)
    glob = [
        view.covered.mean().astype(f) * ones,
        (view.t / view.horizon).astype(f) * ones,
        view.valid.mean().astype(f) * ones,
    ]
    cols = [mine, other, other - mine, nb, jnp.minimum(nearest, 3.0), mean_d, closest,
            view.valid.astype(f), *glob, jnp.linalg.norm(pts, axis=-1) / S]  # fmt: skip
    return jnp.stack(cols, axis=-1)


def mlp_apply(layers, x):
    """A tanh MLP: layers a list of {'w', 'b'}; the last layer is linear."""
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i < len(layers) - 1:
            x = jnp.tanh(x)
    return x


def network_apply(params, feats, mask):
    """The pointer network: feats (..., P, F), mask (..., P) -> (logits (..., P) with -1e9 on
    masked points, value (...,)). params: {'policy': layers, 'value': layers}."""
    logits = mlp_apply(params["policy"], feats)[..., 0]
    logits = jnp.where(mask, logits, -1e9)
    m = mask[..., None].astype(feats.dtype)
    n = jnp.maximum(m.sum(-2), 1.0)
    pooled = jnp.concatenate(
        [(feats * m).sum(-2) / n, jnp.where(mask[..., None], feats, -3.0).max(-2)], axis=-1
    )
    value = mlp_apply(params["value"], pooled)[..., 0]
    return logits, value


@config(static=("sample",))
class PPOPlanner:
    """The trained pointer-network planner. params: the network's weights (data);
    sample: draw from the policy (training) instead of taking its best point."""

    params: dict
    keep_out: float = 60.0
    sample: bool = False

    def __call__(self, view, key):
        feats = point_features(view, self.keep_out)
        logits, value = network_apply(self.params, feats, view.valid)
        if self.sample:
            a = jax.random.categorical(key, logits)
        else:
            a = jnp.argmax(logits)
        a = a.astype(jnp.int32)
        logp = jax.nn.log_softmax(logits)[a]
        return a, {"feats": feats, "mask": view.valid, "action": a, "logp": logp, "value": value}
