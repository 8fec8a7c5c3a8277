"""Hierarchical multi-agent inspection (SPEC section 9): HL planners choose each agent's next
inspection point, the LL policy flies there through the RTA filter and the plant.

``geometry`` (points, graph, ``InspectionParams``), ``task`` (the batched decision rounds on
the closed loop), ``planners`` (greedy, assignment, PPO pointer network) with ``assignment``
(the Hungarian method in JAX), ``hl_export`` (the PPO planner's export format) and ``runner``
(the Monte Carlo runner and its summaries). The planner's training is
``jaxsat.training.hl_ppo``, its sweeps ``jaxsat.sweep.inspection`` (on the one sweep store),
its command ``jaxsat.cli.inspection`` and its figures ``jaxsat.report.inspection_figures``.
"""
