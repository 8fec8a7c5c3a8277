"""The inspection task's parameters, graph and geometry (SPEC section 9).

- ``InspectionParams``: counts (static) and the task's numbers (data);
- ``inspection_points``: a Fibonacci lattice of ``n_points`` unit directions scaled by the
  ellipsoid's semi-axes (Hill frame, m); ``inspection_graph``: each point joined to its
  ``neighbours`` nearest (symmetrized);
- ``draw_geometry``: one episode's points, graph and starts (uniform directions on the
  ellipsoid scaled by ``start_scale``, at rest, kept ``min_start_separation`` m apart);
- ``PlannerView``: what an HL planner sees when an agent decides.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxsat.constants import ACCEPTANCE_RADIUS, WAYPOINT_TIMEOUT
from jaxsat.envs.inspection import fibonacci_directions
from jaxsat.params import config
from jaxsat.validation import check_positive, check_range

__all__ = [
    "InspectionParams",
    "PlannerView",
    "inspection_points",
    "inspection_graph",
    "draw_geometry",
]


@config(static=("n_points", "n_agents", "neighbours", "max_decisions"))
class InspectionParams:
    """The inspection task (SPEC section 9 defaults). Counts are static (they shape arrays);
    semi-axes (m), start scale, acceptance radius (m), timeouts (s), the random-geometry
    spread and the minimum start separation (m) are data.

    geometry_spread: each semi-axis is drawn from U(1 - s, 1 + s) x its value per episode
    (0: the fixed ellipsoid; HL training randomizes the chief geometry with it).
    max_decisions: the most decisions a trainer records per episode (0: 3 x n_points).
    """

    n_points: int = 20
    n_agents: int = 3
    semi_axis_x: float = 200.0
    semi_axis_y: float = 300.0
    semi_axis_z: float = 200.0
    start_scale: float = 1.3
    acceptance: float = ACCEPTANCE_RADIUS
    waypoint_timeout: float = WAYPOINT_TIMEOUT
    horizon: float = 4000.0
    neighbours: int = 4
    geometry_spread: float = 0.0
    min_start_separation: float = 100.0
    max_decisions: int = 0

    def __post_init__(self):
        o = "InspectionParams"
        for name, lo, hi in (("n_points", 1, 1000), ("n_agents", 1, 6), ("neighbours", 1, 50)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"{o}.{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if self.n_agents > self.n_points:
            raise ValueError(
                f"{o}.n_points must be >= n_agents ({self.n_agents}), got {self.n_points}"
            )
        if self.neighbours >= self.n_points and self.n_points > 1:
            raise ValueError(
                f"{o}.neighbours must be in [1, n_points - 1] = [1, {self.n_points - 1}], "
                f"got {self.neighbours}"
            )
        for name in ("semi_axis_x", "semi_axis_y", "semi_axis_z"):
            check_range(o, name, getattr(self, name), 1.0, 1e5)
        check_range(o, "start_scale", self.start_scale, 0.1, 10.0)
        check_positive(o, "acceptance", self.acceptance)
        check_positive(o, "waypoint_timeout", self.waypoint_timeout)
        check_range(o, "horizon", self.horizon, 1.0, 1e6)
        check_range(o, "geometry_spread", self.geometry_spread, 0.0, 0.9)
        check_positive(o, "min_start_separation", self.min_start_separation, allow_zero=True)
        md = self.max_decisions
        if isinstance(md, bool) or not isinstance(md, int) or not 0 <= md <= 100_000:
            raise ValueError(f"{o}.max_decisions must be an integer in [0, 100000], got {md!r}")

    @property
    def semi_axes(self):
        return jnp.stack([jnp.asarray(self.semi_axis_x), jnp.asarray(self.semi_axis_y),
                          jnp.asarray(self.semi_axis_z)])  # fmt: skip

    @property
    def decision_slots(self) -> int:
        return self.max_decisions or 3 * self.n_points

    def min_semi_axis(self) -> float:
        return float(min(self.semi_axis_x, self.semi_axis_y, self.semi_axis_z)) * (
            1.0 - float(self.geometry_spread)
        )


@struct.dataclass
class PlannerView:
    """What the HL planner sees when agent ``agent`` () decides (A agents, P points):
    pos / vel (A, 3) measured Hill positions m and velocities m/s; target (A,) int32 (-1:
    none; the deciding agent's is -1); goal (A, 3) where each agent is heading (its target
    point, or its hold position); covered (P,) bool; valid (P,) bool (not covered, not
    targeted by another agent); points (P, 3) m; adjacency (P, P) bool; t () s, horizon () s."""

    agent: jax.Array
    pos: jax.Array
    vel: jax.Array
    target: jax.Array
    goal: jax.Array
    covered: jax.Array
    valid: jax.Array
    points: jax.Array
    adjacency: jax.Array
    t: jax.Array
    horizon: jax.Array


def inspection_points(n_points: int, semi_axes, dtype=jnp.float32) -> jax.Array:
    """The inspection points (n_points, 3) m: the Fibonacci lattice scaled by semi_axes (3,)."""
    return fibonacci_directions(n_points, dtype) * jnp.asarray(semi_axes, dtype)


def inspection_graph(points: jax.Array, neighbours: int) -> jax.Array:
    """Adjacency (P, P) bool: each point joined to its `neighbours` nearest (symmetrized)."""
    P = points.shape[0]
    if P < 2:
        return jnp.zeros((P, P), bool)
    d = jnp.linalg.norm(points[:, None] - points[None], axis=-1)
    d = jnp.where(jnp.eye(P, dtype=bool), jnp.inf, d)
    _, idx = jax.lax.top_k(-d, neighbours)
    adj = jnp.zeros((P, P), bool).at[jnp.arange(P)[:, None], idx].set(True)
    return adj | adj.T


def draw_geometry(params: InspectionParams, key, dtype=jnp.float32):
    """One episode's geometry -> (points (P, 3), adjacency (P, P), starts (A, 6) at rest).

    Semi-axes: the params' values times U(1 - spread, 1 + spread) each. Starts: uniform
    directions on the ellipsoid scaled by start_scale; each agent takes the first of 16
    candidates at least min_start_separation m from the agents placed before it."""
    k_axes, k_start = jax.random.split(key)
    spread = jnp.asarray(params.geometry_spread, dtype)
    u = jax.random.uniform(k_axes, (3,), dtype, -1.0, 1.0)
    axes = params.semi_axes.astype(dtype) * (1.0 + spread * u)
    points = inspection_points(params.n_points, axes, dtype)
    adj = inspection_graph(points, params.neighbours)
    A, C = params.n_agents, 16
    g = jax.random.normal(k_start, (A, C, 3), dtype)
    cand = g / jnp.linalg.norm(g, axis=-1, keepdims=True) * axes * params.start_scale
    chosen = []
    for k in range(A):  # static, A <= 6
        if chosen:
            prev = jnp.stack(chosen)
            sep = jnp.linalg.norm(cand[k][:, None] - prev[None], axis=-1).min(axis=1)
            ok = sep >= params.min_start_separation
            c = jnp.where(ok.any(), jnp.argmax(ok), jnp.argmax(sep))
        else:
            c = 0
        chosen.append(cand[k, c])
    pos = jnp.stack(chosen)
    return points, adj, jnp.concatenate([pos, jnp.zeros_like(pos)], axis=-1)
