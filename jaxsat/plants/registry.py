"""The plant presets, defined once: ``cw``, ``sim`` (LINCS SIM timing) and ``cps``.

    plant = make_plant("sim")                               # the preset
    plant = make_plant("cps", emulated=(True, False))       # which deputies fly in the lab
    plant = make_plant("sim", overrides={"timing.jitter": 0.2, "mass": 2.0})

Used by ``evaluate.py`` (run, scenario, sweep), ``scripts/``, the benchmarks and training.
Adding a plant: its module in ``jaxsat/plants/`` plus one entry in ``PRESETS``.
Overrides are dotted field paths (``jaxsat.params.replace``); the result is validated.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from jaxsat.constants import DT
from jaxsat.params import replace
from jaxsat.plants.base import Plant
from jaxsat.plants.cps import CPSPlant
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.j2 import J2Plant
from jaxsat.plants.timing import Timing

__all__ = ["SIM_TIMING", "PRESETS", "PLANT_NAMES", "make_plant", "describe"]

#: LINCS SIM control timing of the "sim" and "cps" presets: the plant integrates at 0.1 s, the
#: policy is queried every 1 s +- 0.1 s (uniform) and its action takes effect 0.1 s after the
#: observation. The paper gives no numbers; these are assumptions (docs/sim_plant.md).
SIM_TIMING = Timing(substep=0.1, period=DT, jitter=0.1, latency=0.1)

#: name -> (one-line description, factory(emulated) -> Plant)
PRESETS: dict[str, tuple[str, Callable[[tuple[bool, ...] | None], Plant]]] = {
    "cw": ("linear CW, exact ZOH, synchronous 1 s steps (training dynamics)", lambda e: CWPlant()),
    "sim": (
        "two-body + J2 in ECI, RK4 0.1 s, policy 1 s +- 0.1 s, latency 0.1 s (LINCS SIM)",
        lambda e: J2Plant(timing=SIM_TIMING),
    ),
    "cps": (
        "emulated quadrotor lab at 1/100 scale around the sim plant (LINCS CPS)",
        lambda e: CPSPlant(inner=J2Plant(timing=SIM_TIMING), emulated=e),
    ),
}
PLANT_NAMES = tuple(PRESETS)


def make_plant(
    name: str,
    emulated: tuple[bool, ...] | None = None,
    overrides: Mapping[str, object] | None = None,
) -> Plant:
    """The preset `name` (see PRESETS); emulated marks lab deputies (cps); overrides maps
    dotted field paths to values (validated; a bad path or value raises ValueError)."""
    if name not in PRESETS:
        raise ValueError(f"unknown plant {name!r}; presets: {', '.join(PLANT_NAMES)}")
    plant = PRESETS[name][1](emulated)
    for path, value in (overrides or {}).items():
        try:
            plant = replace(plant, path, value)
        except ValueError as e:
            raise ValueError(f"plant {name!r} override {path} = {value!r}: {e}") from None
    return plant


def describe() -> str:
    """One line per preset."""
    return "\n".join(f"{k:>4}: {v[0]}" for k, v in PRESETS.items())
