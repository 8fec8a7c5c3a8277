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
from jaxsat.plants.randomized import RandomizedPlant
from jaxsat.plants.timing import Timing

__all__ = [
    "SIM_TIMING",
    "PRESETS",
    "PLANT_NAMES",
    "RANDOMIZATION",
    "TRAIN_LAB_RATE",
    "make_plant",
    "randomized_plant",
    "describe",
]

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

#: Per-episode domain randomization of the "cps" preset (``train.py --randomize``): dotted field
#: paths of the CPS plant and uniform ranges around its defaults (in brackets). Timing: policy
#: period jitter [0.1 s] and action latency [0.1 s] of the SIM timing; gusts: the OU std
#: horizontal [0.04] and vertical [0.12 m/s^2] and correlation time [0.5 s]; tracking: the lab
#: controller's PD gains [6.5, 4.0 horizontal; 12, 6 vertical], which set how far the
#: quadrotor lags its reference; motion capture: position noise [0.15 mm]. The thrust lag
#: (0.07 s) and the capture latency (15 ms) are static in the CPS plant (a discretization and a
#: buffer length), so they stay at their defaults (docs/training.md).
RANDOMIZATION: tuple[tuple[str, float, float], ...] = (
    ("inner.timing.jitter", 0.0, 0.2),
    ("inner.timing.latency", 0.05, 0.2),
    ("gust.sigma_h", 0.02, 0.08),
    ("gust.sigma_v", 0.06, 0.24),
    ("gust.tau", 0.25, 1.0),
    ("quad.kp_h", 4.5, 8.5),
    ("quad.kd_h", 3.0, 5.0),
    ("quad.kp_v", 9.0, 15.0),
    ("quad.kd_v", 4.5, 7.5),
    ("mocap.noise_std", 0.75e-4, 3.0e-4),
)

#: Lab rate of the randomized training plant, Hz (the "cps" preset's is 100 Hz; half the
#: substeps make training twice as fast; the capture latency rounds to one 20 ms sample).
TRAIN_LAB_RATE = 50.0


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


def randomized_plant(
    name: str = "cps",
    ranges: tuple[tuple[str, float, float], ...] = RANDOMIZATION,
    overrides: Mapping[str, object] | None = None,
) -> RandomizedPlant:
    """The preset ``name`` (with ``overrides``) inside a RandomizedPlant drawing ``ranges``."""
    return RandomizedPlant(inner=make_plant(name, overrides=overrides), ranges=tuple(ranges))


def describe() -> str:
    """One line per preset."""
    return "\n".join(f"{k:>4}: {v[0]}" for k, v in PRESETS.items())
