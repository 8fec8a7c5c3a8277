"""Experiments as data: agents, starts, waypoint lists (the HL planner's output), RTA, plant.

A scenario is a frozen dataclass; build one in code, or load a JSON/TOML/YAML file
(docs/scenarios.md lists every key with its unit, default and range):

    {"name": "my-standoff", "plant": "sim", "rta": true, "acceptance_radius": 15,
     "waypoint_timeout": 500, "keep_out_radius": 50,
     "rta_params": {"v_c": 2.0},
     "agents": [{"start": [-200, 0, 0], "waypoints": [[300, 0, 0], [-300, 0, 0]]},
                {"start": [0, -200, 0], "start_velocity": [0, 0.5, 0],
                 "waypoints": [[0, 300, 0]], "emulated": true}]}

``keep_out_radius`` is the RTA's collision radius r_c unless ``rta_params`` sets ``r_c``;
``Scenario.rta_params()`` is the RTAParams the scenario's filter uses.

Plants: "cw" (training dynamics, synchronous), "sim" (two-body + J2, asynchronous timing),
"cps" (emulated quadrotor-in-the-loop lab; agents marked ``emulated`` fly in the lab).
Positions are Hill-frame metres relative to the chief (agent 0, at the origin, unactuated).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from jaxsat.constants import (
    ACCEPTANCE_RADIUS,
    DT,
    MAX_HILL_RANGE,
    POSITION_BOUND,
    R_C,
    WAYPOINT_TIMEOUT,
)
from jaxsat.loop import MAX_STEPS
from jaxsat.params import normalize_field
from jaxsat.plants.registry import PLANT_NAMES
from jaxsat.rta import RTAParams
from jaxsat.rta.barriers import RTA_PRESETS  # preset names of [rta_params]
from jaxsat.validation import (
    check_bool,
    check_points,
    check_positive,
    check_vector,
    describe,
    load_input,
)

__all__ = [
    "AgentSpec",
    "Scenario",
    "PLANTS",
    "EXPERIMENTS",
    "RTA_PRESETS",
    "MAX_START_SPEED",
    "MAX_AGENTS",
    "MAX_WAYPOINTS",
    "experiment",
    "load_scenario",
]

PLANTS = PLANT_NAMES  # the plant registry's presets (jaxsat.plants.registry)

#: Largest start speed a scenario accepts, m/s (far above the policy's ~8 m/s).
MAX_START_SPEED = 50.0
#: Most agents / waypoints per agent a scenario may hold (the start check and the RTA's rows
#: are pairwise: 10,000 agents are 10^8 pairs; working memory is bounded by jaxsat.bounds).
MAX_AGENTS = 10_000
MAX_WAYPOINTS = 10_000


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """One deputy: start position (3,) m, its waypoint list ((3,), ...) m and its start velocity
    (3,) m/s (Hill frame; default at rest)."""

    start: tuple[float, float, float]
    waypoints: tuple[tuple[float, float, float], ...]
    emulated: bool = True  # flown in the emulated lab when the plant is "cps"
    start_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        start = check_vector("AgentSpec", "start", self.start, (3,))
        normalize_field(self, "start", tuple(float(v) for v in start))
        vel = check_vector("AgentSpec", "start_velocity", self.start_velocity, (3,))
        if float(np.linalg.norm(vel)) > MAX_START_SPEED:
            raise ValueError(
                f"AgentSpec.start_velocity must have speed <= {MAX_START_SPEED:g} m/s, "
                f"got {list(vel)} ({float(np.linalg.norm(vel)):.3g} m/s)"
            )
        normalize_field(self, "start_velocity", tuple(float(v) for v in vel))
        if len(self.waypoints) == 0:
            raise ValueError("AgentSpec.waypoints must hold at least one waypoint, got none")
        wps = []
        for i, w in enumerate(self.waypoints):
            wps.append(
                tuple(float(v) for v in check_vector("AgentSpec", f"waypoints[{i}]", w, (3,)))
            )
        normalize_field(self, "waypoints", tuple(wps))


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A multi-agent waypoint-following experiment (SPEC section 6)."""

    name: str
    agents: tuple[AgentSpec, ...]
    plant: str = "cw"
    rta: bool = False
    acceptance_radius: float = ACCEPTANCE_RADIUS  # m
    waypoint_timeout: float = WAYPOINT_TIMEOUT  # s per waypoint task
    position_bound: float = POSITION_BOUND  # m: every start and waypoint within this box
    keep_out_radius: float = R_C  # m: the RTA's r_c (unless rta_config sets it); start check
    #: ``[rta_params]`` of a file: ((RTAParams field or "preset", value), ...), sorted
    rta_config: tuple = ()

    def __post_init__(self):
        o = f"Scenario {self.name!r}"
        if self.plant not in PLANTS:
            raise ValueError(f"{o}: plant must be one of {PLANTS}, got {self.plant!r}")
        if not isinstance(self.rta, bool):
            raise ValueError(f"{o}: rta must be true or false, got {self.rta!r}")
        check_positive(o, "position_bound", self.position_bound, hi=MAX_HILL_RANGE)
        check_positive(o, "acceptance_radius", self.acceptance_radius, hi=self.position_bound)
        # the longest run (every task timing out) must fit jaxsat.loop's step limit at DT
        check_positive(o, "waypoint_timeout", self.waypoint_timeout, hi=MAX_STEPS * DT / 1.25)
        check_positive(
            o, "keep_out_radius", self.keep_out_radius, allow_zero=True, hi=MAX_HILL_RANGE
        )
        cfg = self.rta_config
        if isinstance(cfg, dict):
            cfg = tuple(sorted(cfg.items()))
        normalize_field(self, "rta_config", tuple((str(k), v) for k, v in cfg))
        try:
            rta_p = self.rta_params()  # validated now, before anything compiles
        except ValueError as e:
            raise ValueError(f"{o}: [rta_params]: {e}") from None
        agents = tuple(a if isinstance(a, AgentSpec) else AgentSpec(**a) for a in self.agents)
        normalize_field(self, "agents", agents)
        if not agents:
            raise ValueError(f"{o}: agents must hold at least one deputy")
        if len(agents) > MAX_AGENTS:
            raise ValueError(f"{o}: {len(agents):,} agents is more than {MAX_AGENTS:,}")
        b = self.position_bound
        for i, a in enumerate(agents, start=1):
            far = np.max(np.abs(np.array((a.start,) + a.waypoints)), axis=1) > b
            if far.any():
                j = int(np.argmax(far))
                what = "start" if j == 0 else f"waypoint {j}"
                w = ((a.start,) + a.waypoints)[j]
                raise ValueError(
                    f"{o}: agent {i} {what} {list(w)} is out of bounds (|x|, |y|, |z| <= {b:g} m)"
                )
        radius, what = self.keep_out_radius, f"keep_out_radius = {self.keep_out_radius:g} m"
        if self.rta and rta_p.r_c > radius:
            radius, what = rta_p.r_c, f"the RTA's r_c = {rta_p.r_c:g} m ([rta_params])"
        pts = np.concatenate([np.zeros((1, 3)), np.array([a.start for a in agents])])
        close = check_points(pts, radius)  # vectorized: 10,000 agents in well under a second
        if close is not None:
            i, j, d = close
            who = "the chief" if i == 0 else f"agent {i}"
            raise ValueError(
                f"{o}: agent {j} starts {d:.1f} m from {who}, inside the keep-out radius ({what})"
            )

    def rta_settings(self) -> tuple[str, dict]:
        """(preset name, RTAParams fields) of this scenario's filter: ``rta_config``'s preset
        (default "default") and fields, r_c = keep_out_radius unless it sets r_c (validated
        names; the values are validated by RTAParams)."""
        import dataclasses as dc

        cfg = dict(self.rta_config)
        name = cfg.pop("preset", "default")
        if name not in RTA_PRESETS:
            raise ValueError(f"preset must be one of {list(RTA_PRESETS)}, got {name!r}")
        known = {f.name for f in dc.fields(RTAParams)}
        bad = sorted(set(cfg) - known)
        if bad:
            raise ValueError(f"unknown RTA parameter(s) {bad}; known: preset, {sorted(known)}")
        if "r_c" not in cfg and self.keep_out_radius > 0:
            cfg["r_c"] = float(self.keep_out_radius)
        return name, cfg

    def rta_params(self):
        """The RTAParams of this scenario's filter (``rta_settings``; the robust preset at its
        defaults: ``jaxsat.experiment.make_filter`` fits it to the plant's timing)."""

        name, cfg = self.rta_settings()
        return RTAParams.preset(name, **cfg)

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def max_waypoints(self) -> int:
        return max(len(a.waypoints) for a in self.agents)

    @property
    def total_targets(self) -> int:
        return sum(len(a.waypoints) for a in self.agents)

    @property
    def horizon_s(self) -> float:
        """Longest possible run: every waypoint task of the longest list timing out."""
        return self.max_waypoints * self.waypoint_timeout

    def arrays(self) -> dict[str, np.ndarray]:
        """Padded arrays: start (A,3) m, start_velocity (A,3) m/s, waypoints (A,W,3) m,
        n_waypoints (A,), emulated (A,)."""
        A, W = self.n_agents, self.max_waypoints
        wps = np.zeros((A, W, 3))
        for i, a in enumerate(self.agents):
            wps[i, : len(a.waypoints)] = a.waypoints
            wps[i, len(a.waypoints) :] = a.waypoints[-1]
        return {
            "start": np.array([a.start for a in self.agents], dtype=np.float64),
            "start_velocity": np.array([a.start_velocity for a in self.agents], np.float64),
            "waypoints": wps,
            "n_waypoints": np.array([len(a.waypoints) for a in self.agents], dtype=np.int32),
            "emulated": np.array([a.emulated for a in self.agents], dtype=bool),
        }

    def replace(self, **kw) -> Scenario:
        return dataclasses.replace(self, **kw)

    @classmethod
    def from_dict(cls, d: dict) -> Scenario:
        """A Scenario from the file format's mapping, types checked strictly: numbers are
        numbers (a bool or a string is refused, not converted), flags are true/false."""
        if not isinstance(d, dict):
            raise ValueError(f"Scenario: the top level must be a mapping, got {describe(d)}")
        d = dict(d)
        if "rta_params" in d:
            rp = d.pop("rta_params")
            if not isinstance(rp, dict):
                raise ValueError(f"Scenario: rta_params must be a table/mapping, got {rp!r}")
            d["rta_config"] = tuple(sorted(rp.items()))
        known = ({f.name for f in dataclasses.fields(cls)} - {"rta_config"}) | {"rta_params"}
        unknown = set(d) - known - {"rta_config"}
        if unknown:
            raise ValueError(
                f"Scenario: unknown field(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        if "agents" not in d or "name" not in d:
            raise ValueError("Scenario: 'name' and 'agents' are required")
        if not isinstance(d["name"], str) or not d["name"].strip():
            raise ValueError(
                f"Scenario: name must be a non-empty string, got {describe(d['name'])}"
            )
        if not isinstance(d["agents"], list) or not d["agents"]:
            raise ValueError(
                f"Scenario: agents must be a non-empty list of agent tables, got "
                f"{describe(d['agents'])}"
            )
        if len(d["agents"]) > MAX_AGENTS:
            raise ValueError(
                f"Scenario: {len(d['agents']):,} agents is more than the {MAX_AGENTS:,} a "
                "scenario may have"
            )
        agents = [_agent_from_dict(i, a) for i, a in enumerate(d["agents"], start=1)]
        return cls(**{**d, "agents": tuple(agents)})

    def to_dict(self) -> dict:
        """Plain dict in the file format (``rta_params`` a mapping); ``from_dict`` inverts it."""
        d = dataclasses.asdict(self)
        d["rta_params"] = dict(d.pop("rta_config"))
        return d


def _agent_from_dict(i: int, a) -> AgentSpec:
    """Agent i (1-based) of a scenario file: start, waypoints, emulated, start_velocity."""
    if not isinstance(a, dict):
        raise ValueError(f"Scenario: agent {i} must be a mapping, got {describe(a)}")
    fields = {"start", "waypoints", "emulated", "start_velocity"}
    bad = set(a) - fields
    if bad:
        raise ValueError(
            f"Scenario: agent {i} has unknown field(s) {sorted(bad)}; known: {sorted(fields)}"
        )
    if "start" not in a or "waypoints" not in a:
        raise ValueError(f"Scenario: agent {i} needs 'start' and 'waypoints'")
    wps = a["waypoints"]
    if not isinstance(wps, list) or not wps or not all(isinstance(w, list) for w in wps):
        raise ValueError(
            f"Scenario: agent {i} waypoints must be a non-empty list of [x, y, z] lists (m), "
            f"got {describe(wps)}"
        )
    if len(wps) > MAX_WAYPOINTS:
        raise ValueError(
            f"Scenario: agent {i} has {len(wps):,} waypoints, more than the {MAX_WAYPOINTS:,} "
            "an agent may have"
        )
    try:
        return AgentSpec(
            a["start"],
            tuple(wps),
            check_bool("AgentSpec", "emulated", a.get("emulated", True)),
            a.get("start_velocity", (0.0, 0.0, 0.0)),
        )
    except ValueError as e:
        raise ValueError(f"Scenario: agent {i}: {e}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Scenario from a .json, .toml or .yaml/.yml file (errors name the file)."""
    return load_input(path, "scenario file", Scenario.from_dict)


# --- the paper's three experiments (SPEC section 6) -------------------------------------------
_X_LEGS = ((300.0, 0.0, 0.0), (-300.0, 0.0, 0.0), (300.0, 0.0, 0.0), (-300.0, 0.0, 0.0))
_Y_LEGS = ((0.0, 300.0, 0.0), (0.0, -300.0, 0.0), (0.0, 300.0, 0.0), (0.0, -300.0, 0.0))
AGENT_1 = AgentSpec((-200.0, 0.0, 0.0), _X_LEGS, emulated=True)
# In the paper's Exp 2/3 only agent 1 flew a quadrotor; agent 2 was simulated.
AGENT_2 = AgentSpec((0.0, -200.0, 0.0), _Y_LEGS, emulated=False)

EXPERIMENTS = {
    "exp1": Scenario("exp1", (AGENT_1,), rta=False),
    "exp2": Scenario("exp2", (AGENT_1, AGENT_2), rta=False),
    "exp3": Scenario("exp3", (AGENT_1, AGENT_2), rta=True),
}

#: Straight-line length of Exp 1's legs: 500 + 3 x 600 = 2300 m (the training-baseline scale).
EXP1_STRAIGHT_M = 500.0 + 3 * 600.0
assert math.isclose(
    EXP1_STRAIGHT_M,
    sum(
        np.linalg.norm(np.subtract(b, a))
        for a, b in zip((AGENT_1.start,) + AGENT_1.waypoints[:-1], AGENT_1.waypoints, strict=True)
    ),
)


def experiment(name: str, plant: str = "cw") -> Scenario:
    """One of the paper's experiments ('exp1', 'exp2', 'exp3') on a plant ('cw', 'sim', 'cps')."""
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {sorted(EXPERIMENTS)}, got {name!r}")
    return EXPERIMENTS[name].replace(plant=plant)
