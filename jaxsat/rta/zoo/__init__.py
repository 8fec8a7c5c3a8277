"""The RTA zoo: the run-time-assurance kinds (explicit/implicit Simplex, explicit/implicit
ASIF) over one constraint protocol, batched over states and agents, jit/vmap-able.

make(name, **params) -> filt;  filt(state (..., d), u_des (..., dim), step_size) -> (u, ZooInfo)
names() -> the registered names;  ZooRTA(filt): a 3D filter as ClosedLoop(rta=...);
Cascade(filters): filters in order; Constraint / docking_constraints: the constraint protocol.
"""

from jaxsat.rta.zoo.adapter import ZooRTA, ZooRTAInfo
from jaxsat.rta.zoo.base import ZooInfo, binding_fractions
from jaxsat.rta.zoo.cascade import Cascade
from jaxsat.rta.zoo.constraints import Constraint, docking_constraints
from jaxsat.rta.zoo.registry import make, names

__all__ = [
    "Cascade",
    "Constraint",
    "ZooInfo",
    "ZooRTA",
    "ZooRTAInfo",
    "binding_fractions",
    "docking_constraints",
    "make",
    "names",
]
