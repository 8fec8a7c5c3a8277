"""The sweep's factor table, derived from the config classes' fields (it cannot drift).

A factor is either a scenario-level choice (experiment, plant preset, RTA on/off, geometry,
timeout) or a field of a config class under its own name: every RTAParams field (``r_c``,
``g0``, ``roundabout``, ...), the timing fields (``jitter``, ``latency``, ...), the chief orbit
(``orbit_a``, ...) and the emulated lab (``gust_sigma_h``, ``mocap_noise_std``, ``quad_kp_h``,
``safety_brake_accel``, ...). Whether a factor is data (a per-run input of one compiled
program) or structure (it selects a program) is read from the class (``jaxsat.params``):
``Factor.batched``. Runs that differ only in data share one program.
"""

from __future__ import annotations

import dataclasses

from jaxsat.dynamics.quadrotor import GustParams, MocapParams, QuadParams, SafetyParams
from jaxsat.params import data_fields
from jaxsat.plants.j2 import ChiefOrbit
from jaxsat.plants.registry import PLANT_NAMES
from jaxsat.plants.timing import Timing
from jaxsat.rta.barriers import RTAParams
from jaxsat.scenarios import EXPERIMENTS

__all__ = ["Factor", "FACTORS", "plant_path", "factor_table_markdown"]


@dataclasses.dataclass(frozen=True)
class Factor:
    """A sweep factor: value kind, what it acts on, its field path and whether it is data."""

    name: str
    kind: str  # "float" | "int" | "bool" | "choice"
    target: str  # "scenario" | "geometry" | "rta" | "timing" | "orbit" | "cps"
    batched: bool  # data: a per-run input of one program; else it selects the program
    doc: str
    choices: tuple = ()
    field: str = ""  # dotted field path on the target object (rta: on RTAParams)

    @property
    def attr(self) -> str:
        return self.field or self.name


_SCENARIO = (
    Factor(
        "experiment", "choice", "scenario", False, "base experiment", tuple(sorted(EXPERIMENTS))
    ),
    Factor("plant", "choice", "scenario", False, "plant preset", PLANT_NAMES),
    Factor("rta", "bool", "scenario", False, "RTA filter on/off"),
    Factor("waypoint_timeout", "float", "scenario", True, "s per waypoint task"),
    Factor("waypoint_scale", "float", "geometry", True, "factor on every waypoint"),
    Factor("start_offset_x", "float", "geometry", True, "added to every start x, m"),
    Factor("start_offset_y", "float", "geometry", True, "added to every start y, m"),
    Factor("start_offset_z", "float", "geometry", True, "added to every start z, m"),
    Factor("acceptance_radius", "float", "geometry", True, "waypoint acceptance radius, m"),
)

#: (target, config class, factor-name prefix, doc prefix)
_CONFIGS = (
    ("rta", RTAParams, "", "RTAParams"),
    ("timing", Timing, "", "Timing"),
    ("orbit", ChiefOrbit, "orbit_", "ChiefOrbit"),
    ("cps", GustParams, "gust_", "GustParams"),
    ("cps", MocapParams, "mocap_", "MocapParams"),
    ("cps", QuadParams, "quad_", "QuadParams"),
    ("cps", SafetyParams, "safety_", "SafetyParams"),
)
_CPS_FIELD = {GustParams: "gust", MocapParams: "mocap", QuadParams: "quad", SafetyParams: "safety"}


def _kind(default) -> str | None:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    return None  # tuples, strings: not sweepable by value


def _config_factors():
    out = []
    for target, cls, prefix, owner in _CONFIGS:
        data = set(data_fields(cls))
        for f in dataclasses.fields(cls):
            kind = _kind(f.default)
            if kind is None:
                continue
            head = {"rta": "", "timing": "timing.", "orbit": "orbit."}.get(target)
            path = (head if head is not None else _CPS_FIELD[cls] + ".") + f.name
            doc = f"{owner}.{f.name}"
            out.append(Factor(prefix + f.name, kind, target, f.name in data, doc, (), path))
    return tuple(out)


FACTORS: dict[str, Factor] = {f.name: f for f in _SCENARIO + _config_factors()}


def plant_path(factor: Factor, plant: str) -> str | None:
    """The dotted field path of a plant factor on the preset `plant` (None: does not apply)."""
    if factor.target in ("timing", "orbit"):
        if plant == "sim":
            return factor.field
        if plant == "cps":
            return "inner." + factor.field
        return None
    if factor.target == "cps":
        return factor.field if plant == "cps" else None
    return None


def factor_table_markdown() -> str:
    """The factor table as Markdown (docs/sweeps.md holds its output)."""
    rows = ["| factor | kind | acts on | data or structure | field |", "|---|---|---|---|---|"]
    for f in FACTORS.values():
        role = "data (one program)" if f.batched else "structure (groups programs)"
        rows.append(f"| `{f.name}` | {f.kind} | {f.target} | {role} | {f.doc} |")
    return "\n".join(rows)
