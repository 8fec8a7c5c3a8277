"""Plants: one interface (init / step / observe) over CW, J2 + timing and emulated hardware."""

from jaxsat.plants.base import Plant, PlantState
from jaxsat.plants.cw import CWPlant

__all__ = ["Plant", "PlantState", "CWPlant"]
