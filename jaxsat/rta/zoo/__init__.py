"""The RTA zoo: the run-time-assurance kinds (explicit/implicit Simplex, explicit/implicit
ASIF) over one constraint protocol, batched over states and agents, jit/vmap-able.

make(name, **params) -> filt;  filt(state (..., d), u_des (..., dim), step_size) -> (u, ZooInfo)
names() -> the registered names; parameters(name) -> what make takes; rta_setting(value) ->
a command's --rta value checked (off, a preset or a zoo name); ZooRTA(filt): a 3D filter as
ClosedLoop(rta=...); Cascade(filters): filters in order; Latched / DeltaVSwitching: stateful
kinds (init/step); MultiAgentFilter: one ASIF per deputy with deputy-deputy rows;
Constraint / docking_constraints: the constraint protocol.
"""

from jaxsat.rta.zoo.adapter import ZooRTA, ZooRTAInfo, zoo_rta
from jaxsat.rta.zoo.base import ZooInfo, binding_fractions
from jaxsat.rta.zoo.cascade import Cascade
from jaxsat.rta.zoo.constraints import Constraint, docking_constraints
from jaxsat.rta.zoo.latched import DeltaVSwitching, Latched
from jaxsat.rta.zoo.multiagent import MultiAgentFilter
from jaxsat.rta.zoo.registry import is_zoo_filter, make, names, parameters, rta_setting

__all__ = [
    "Cascade",
    "Constraint",
    "DeltaVSwitching",
    "Latched",
    "MultiAgentFilter",
    "ZooInfo",
    "ZooRTA",
    "ZooRTAInfo",
    "binding_fractions",
    "docking_constraints",
    "is_zoo_filter",
    "make",
    "names",
    "parameters",
    "rta_setting",
    "zoo_rta",
]
