"""Physics as pure functions: CW relative dynamics, two-body + J2 orbits, frames, lab models."""

from jaxsat.dynamics.cw import cw_discretize, cw_drift, cw_matrices, mean_motion
from jaxsat.dynamics.orbit import eci_to_hill, elements_to_eci, gravity_j2, hill_to_eci

__all__ = ["cw_discretize", "cw_drift", "cw_matrices", "mean_motion"]
__all__ += ["gravity_j2", "eci_to_hill", "hill_to_eci", "elements_to_eci"]
