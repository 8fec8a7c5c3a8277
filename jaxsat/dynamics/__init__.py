"""Physics as pure functions: CW relative dynamics, two-body + J2 orbits, frames, lab models."""

from jaxsat.dynamics.cw import cw_discretize, cw_drift, cw_matrices, mean_motion

__all__ = ["cw_discretize", "cw_drift", "cw_matrices", "mean_motion"]
