"""Physical and convention constants: the one home of each value (SI units).

Earth model: EGM96 (NIMA TR8350.2 / Lemoine et al. 1998, NASA/TP-1998-206861). The controller
conventions (thrust bound, mass, control period, observation scale) and the RTA limits are the
paper's (SPEC sections 4 and 5). Plain Python floats, no jax: safe to import anywhere.
"""

from __future__ import annotations

import math

__all__ = [
    "MU_EARTH",
    "R_EARTH",
    "J2_EARTH",
    "CHIEF_ALTITUDE",
    "CHIEF_INCLINATION_DEG",
    "N_DEFAULT",
    "DEPUTY_MASS",
    "F_C",
    "DT",
    "OBS_POSITION_SCALE",
    "R_C",
    "MAX_HILL_RANGE",
    "V_C",
    "A_C",
    "ACCEPTANCE_RADIUS",
    "WAYPOINT_TIMEOUT",
    "POSITION_BOUND",
    "RTA_PRESET_NAMES",
    "RTA_SETTINGS",
]

# --- Earth (EGM96) ---------------------------------------------------------------------------
MU_EARTH = 3.986004418e14  #: m^3/s^2, gravitational parameter GM
R_EARTH = 6378136.3  #: m, equatorial radius
J2_EARTH = 1.0826267e-3  #: dimensionless, J2 = -sqrt(5) C20 (normalized C20 = -4.84165371736e-4)

# --- default chief orbit -----------------------------------------------------------------------
CHIEF_ALTITUDE = 500e3  #: m, altitude of the default circular chief orbit
CHIEF_INCLINATION_DEG = 51.6  #: deg, inclination of the default chief orbit (SIM plant)
#: rad/s, mean motion of the 500 km circular chief orbit, sqrt(mu / a^3) (~1.1068e-3)
N_DEFAULT = math.sqrt(MU_EARTH / (R_EARTH + CHIEF_ALTITUDE) ** 3)

# --- controller conventions (training env, scenario runner, RTA) -------------------------------
DEPUTY_MASS = 1.0  #: kg, deputy mass
F_C = 1.0  #: N, per-axis thrust bound (thrust = F_C * action, action in [-1, 1])
DT = 1.0  #: s, control period (policy step)
OBS_POSITION_SCALE = 1000.0  #: m, observation position = (r - goal) / OBS_POSITION_SCALE
#: m, the largest relative distance an input may set (positions, bounds, radii): 100 km,
#: 1.5% of the chief's orbit radius, where the Hill-frame (CW) model the policy and the RTA
#: use still holds. The RTA's ranges (r_c, v_c, ...) derive from it (jaxsat.rta.barriers).
MAX_HILL_RANGE = 1.0e5

# --- RTA limits (paper's table) -----------------------------------------------------------------
R_C = 50.0  #: m, collision radius
V_C = 3.0  #: m/s, speed limit
A_C = 1.732  #: m/s^2, acceleration limit

# --- waypoint tasks (SPEC sections 4 and 6) -----------------------------------------------------
ACCEPTANCE_RADIUS = 15.0  #: m, a waypoint counts as reached within this distance
WAYPOINT_TIMEOUT = 500.0  #: s, a waypoint task (and a training episode) ends after this long
POSITION_BOUND = 1500.0  #: m, the box every start and goal lies in (training: out of bounds)

# --- the RTA filter: one spelling in every command, config and file -----------------------------
RTA_PRESET_NAMES = ("pure", "default", "robust")  #: the paper's filter, ours, the robust one
RTA_SETTINGS = ("off", *RTA_PRESET_NAMES)  #: "off" (no filter) or a preset

# --- tasks -----------------------------------------------------------------------------------
#: The task of a run or policy that names none (the paper's waypoint task, SPEC section 4)
DEFAULT_TASK = "waypoint"
