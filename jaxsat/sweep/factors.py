"""The sweep's factor table, derived from the config classes' fields (it cannot drift).

A factor is either a scenario-level choice (experiment, plant preset, RTA on/off, geometry,
timeout) or a field of a config class under its own name: every RTAParams field (``r_c``,
``g0``, ``roundabout``, ...), the timing fields (``jitter``, ``latency``, ...), the chief orbit
(``orbit_a``, ...) and the emulated lab (``gust_sigma_h``, ``mocap_noise_std``, ``quad_kp_h``,
``safety_brake_accel``, ...), the J2 plant's own numbers (``j2_mass``, ``j2_mu``, ...) and the CW
plant's (``cw_n``, ``cw_mass``). A plant factor applies wherever its class sits inside a preset
(found by type: a new preset needs no entry). Its role is read from the class
(``jaxsat.params``): data (a per-run input of one program), grouped (data that also sets a
derived static value, e.g. the substep counts) or structure (it selects the program).
"""

from __future__ import annotations

import dataclasses

import jax

from jaxsat.dynamics.lab_safety import SafetyParams
from jaxsat.dynamics.quadrotor import GustParams, MocapParams, QuadParams
from jaxsat.inspection.geometry import InspectionParams
from jaxsat.inspection.planners import PLANNER_NAMES
from jaxsat.params import data_fields
from jaxsat.plants.cw import CWPlant
from jaxsat.plants.j2 import ChiefOrbit, J2Plant
from jaxsat.plants.registry import PLANT_NAMES
from jaxsat.plants.timing import Timing
from jaxsat.rta.barriers import RTA_PRESETS, RTAParams
from jaxsat.rta.zoo.registry import closed_loop_names
from jaxsat.scenarios import EXPERIMENTS

__all__ = [
    "Factor",
    "FACTORS",
    "INSPECTION_FACTORS",
    "ROLES",
    "find_path",
    "plant_path",
    "factor_label",
    "factor_table_markdown",
]


ROLES = {
    "data": "data (one program)",
    "grouped": "data; levels that change derived counts or constants are separate programs",
    "structure": "structure (groups programs)",
}


@dataclasses.dataclass(frozen=True)
class Factor:
    """A sweep factor: value kind, what it acts on, its field and its role.

    role: "data" (a per-run input of one program), "grouped" (data, but it also sets static
    values derived from it: the timing's substep counts, the CW plant's exact matrices, so
    levels that change those are separate programs), or "structure" (it selects the program).
    cls: the config class whose field it sets (None for the scenario-level factors).
    """

    name: str
    kind: str  # "float" | "int" | "bool" | "choice"
    target: str  # "scenario" | "geometry" | "rta" | "plant"
    role: str
    doc: str
    choices: tuple = ()
    field: str = ""  # the field on the target object (rta: on RTAParams)
    cls: type | None = None

    @property
    def batched(self) -> bool:
        """A per-run input of one compiled program, whatever its levels."""
        return self.role == "data"

    @property
    def attr(self) -> str:
        return self.field or self.name


_SCENARIO = (
    Factor(
        "experiment",
        "choice",
        "scenario",
        "structure",
        "base experiment",
        tuple(sorted(EXPERIMENTS)),
    ),
    Factor("plant", "choice", "scenario", "structure", "plant preset", PLANT_NAMES),
    Factor("rta", "bool", "scenario", "structure", "RTA filter on/off"),
    Factor(
        "rta_preset",
        "choice",
        "rta",
        "structure",
        "RTAParams.preset: pure / default / robust, or an RTA zoo filter name",
        RTA_PRESETS + closed_loop_names(),
        "preset",
    ),
    Factor("waypoint_timeout", "float", "scenario", "data", "s per waypoint task"),
    Factor("waypoint_scale", "float", "geometry", "data", "factor on every waypoint"),
    Factor("start_offset_x", "float", "geometry", "data", "added to every start x, m"),
    Factor("start_offset_y", "float", "geometry", "data", "added to every start y, m"),
    Factor("start_offset_z", "float", "geometry", "data", "added to every start z, m"),
    Factor("acceptance_radius", "float", "geometry", "data", "waypoint acceptance radius, m"),
)

#: (config class, factor-name prefix): the RTA's parameters, and every parameter class found
#: inside a plant preset (by type, wherever it sits: a new preset needs no entry here)
_CONFIGS = (
    (RTAParams, ""),
    (Timing, ""),
    (ChiefOrbit, "orbit_"),
    (J2Plant, "j2_"),
    (CWPlant, "cw_"),
    (GustParams, "gust_"),
    (MocapParams, "mocap_"),
    (QuadParams, "quad_"),
    (SafetyParams, "safety_"),
)
#: RTAParams fields that are not factors: the robust preset takes them from the run's plant
#: (``jaxsat.rta.presets.rta_params``), and their names are the timing's factors
_NOT_FACTORS = {RTAParams: ("latency", "jitter")}


def _kind(default) -> str | None:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    return None  # tuples, strings, nested configs: not sweepable by value


def _role(cls, name: str, default) -> str:
    """Read from the class: static field -> structure; a data field whose change alters the
    pytree structure (a derived static value) -> grouped; else data."""
    if name not in data_fields(cls):
        return "structure"
    base = cls()
    if isinstance(default, float):
        tries = (default * 0.9, default * 1.1, default + 1e-3, default - 1e-3, 0.5)
    else:
        tries = (default + 1, default - 1)
    for other in tries:
        if other == default:
            continue
        try:
            moved = dataclasses.replace(base, **{name: other})
        except ValueError:
            continue  # outside the field's range: try another value
        same = jax.tree.structure(base) == jax.tree.structure(moved)
        return "data" if same else "grouped"
    raise RuntimeError(f"{cls.__name__}.{name}: no valid value near {default!r} to probe")


def _config_factors():
    out = []
    for cls, prefix in _CONFIGS:
        for f in dataclasses.fields(cls):
            kind = _kind(f.default)
            if kind is None or f.name in _NOT_FACTORS.get(cls, ()):
                continue
            target = "rta" if cls is RTAParams else "plant"
            role = _role(cls, f.name, f.default)
            doc = f"{cls.__name__}.{f.name}"
            out.append(Factor(prefix + f.name, kind, target, role, doc, (), f.name, cls))
    return tuple(out)


FACTORS: dict[str, Factor] = {f.name: f for f in _SCENARIO + _config_factors()}


def _inspection_factors():
    """The inspection sweep's factors: the planner, the plant and RTA preset, and every
    InspectionParams field under its own name (counts are structure, the numbers data)."""
    out = [
        Factor("planner", "choice", "inspection", "structure", "HL planner", PLANNER_NAMES),
        FACTORS["plant"],
        dataclasses.replace(  # the HL planners' filter: the paper's presets only
            FACTORS["rta_preset"],
            doc="RTAParams.preset: pure / default / robust",
            choices=RTA_PRESETS,
        ),
    ]
    for f in dataclasses.fields(InspectionParams):
        kind = _kind(f.default)
        if kind is None or f.name == "max_decisions":
            continue
        role = _role(InspectionParams, f.name, f.default)
        out.append(
            Factor(
                f.name,
                kind,
                "inspection",
                role,
                f"InspectionParams.{f.name}",
                (),
                f.name,
                InspectionParams,
            )
        )
    return {f.name: f for f in out}


#: Factors of an inspection sweep (a design with ``task = "inspection"``, docs/inspection.md).
INSPECTION_FACTORS: dict[str, Factor] = _inspection_factors()


def find_path(obj, cls, prefix: str = "") -> str | None:
    """Dotted path of the first instance of `cls` in obj's dataclass fields ("" for obj)."""
    if isinstance(obj, cls):
        return prefix
    if not dataclasses.is_dataclass(obj):
        return None
    for f in dataclasses.fields(obj):
        sub = find_path(getattr(obj, f.name), cls, f"{prefix}{f.name}.")
        if sub is not None:
            return sub
    return None


def plant_path(factor: Factor, plant) -> str | None:
    """The dotted field path of a plant factor on a plant object (None: does not apply)."""
    if factor.target != "plant":
        return None
    where = find_path(plant, factor.cls)
    return None if where is None else where + factor.field


def factor_table_markdown(table=None) -> str:
    """The factor table as Markdown (docs/sweeps.md holds its output; docs/inspection.md that
    of INSPECTION_FACTORS)."""
    rows = ["| factor | kind | acts on | role | field |", "|---|---|---|---|---|"]
    for f in (FACTORS if table is None else table).values():
        rows.append(f"| `{f.name}` | {f.kind} | {f.target} | {ROLES[f.role]} | {f.doc} |")
    return "\n".join(rows)


#: Units of factors whose doc does not end in ", <unit>" (RTAParams, Timing, ... fields).
_FACTOR_UNITS = {
    "r_c": "m",
    "v_c": "m/s",
    "a_c": "m/s^2",
    "f_c": "N",
    "mass": "kg",
    "g0": "1/s",
    "g1": "1/s",
    "g2": "1/s",
    "dt": "s",
    "beta": "N",
    "active_tol": "N",
    "waypoint_timeout": "s",
    "substep": "s",
    "period": "s",
    "jitter": "s",
    "latency": "s",
}


def factor_label(f: str) -> str:
    """Factor name with its unit (its doc's ', <unit>' tail or the table above), if any."""
    fac = FACTORS.get(f)
    unit = _FACTOR_UNITS.get(fac.attr.rsplit(".", 1)[-1] if fac else f, "")
    if fac and not unit and ", " in fac.doc:
        tail = fac.doc.rsplit(", ", 1)[1]
        unit = tail if len(tail) <= 8 else ""
    return f"{f} [{unit}]" if unit else f
