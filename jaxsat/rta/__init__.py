"""Runtime assurance: the paper's high-order CBF QP safety filter, exact, batched, differentiable.

solve_relaxed_qp(G, h, u_nom, gamma) -> u      the exact relaxed-QP minimiser (qp.py)
rta_rows(own, others, others_acc, own_acc, n, params) -> (G, h)   constraint rows
RTAFilter(params)(rel, acc, nominal, n) -> (thrust, RTAInfo)     all deputies at once
"""

from jaxsat.rta.barriers import RTA_PRESETS, RTAParams, roundabout_bias, rta_rows
from jaxsat.rta.filter import RTAFilter, RTAInfo
from jaxsat.rta.qp import piece_solve, qp_objective, qp_residual, solve_relaxed_qp

__all__ = [
    "RTA_PRESETS",
    "RTAFilter",
    "RTAInfo",
    "RTAParams",
    "piece_solve",
    "qp_objective",
    "qp_residual",
    "roundabout_bias",
    "rta_rows",
    "solve_relaxed_qp",
]
