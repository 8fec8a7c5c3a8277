"""Plants: one interface (init / step / observe) over CW, J2 + timing and emulated hardware."""

from jaxsat.plants.base import Plant, PlantState
from jaxsat.plants.cps import CPSPlant, CPSState
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.j2 import ChiefOrbit, J2Plant, J2State
from jaxsat.plants.noisy import NoisyPlant, NoisyState
from jaxsat.plants.timing import Timing

__all__ = ["Plant", "PlantState", "CWPlant"]
__all__ += ["ChiefOrbit", "J2Plant", "J2State", "Timing"]
__all__ += ["CPSPlant", "CPSState", "NoisyPlant", "NoisyState"]
