"""Rare events: the probability of low-likelihood failures and the scenarios that cause them.

    python evaluate.py rare examples/rare_exp3.toml --json out.json --figure out.png

    cfg = load_rare_config("examples/rare_exp3.toml")
    res = run_rare(cfg, jaxsat.load_policy())          # res.summary: the JSON result

A config (TOML, YAML or JSON; docs/rare.md) names a scenario, plant, RTA preset, an event
``"<metric> <op> <threshold>"`` on a column of the run table (a list: any of them), a method,
a budget of runs, a seed and the uncertain factors (sweep factor names) with their
distributions. Methods: ``mc`` (plain Monte Carlo, Clopper-Pearson interval), ``ce``
(multilevel cross-entropy importance sampling, interval from the weighted variance, effective
sample size), ``search`` (worst case in the box by projected gradient ascent through the
closed loop, beside random search at the same budget).

Every batch of runs is the sweep engine's (``jaxsat.sweep``: plan, batched chunk program,
stores): one compile per structure, resumable stage by stage, a progress bar per level.
Modules: ``config``, ``stats`` (estimators), ``engine`` (the methods), ``search`` (gradient
program and surrogates), ``figure``, ``cli`` (``evaluate.py rare``).
"""

from __future__ import annotations

from jaxsat.rare.config import RTA_PRESETS, RareConfig, load_rare_config
from jaxsat.rare.engine import RareResult, run_ce, run_mc, run_rare, run_search
from jaxsat.rare.spec import Event, Perturb, parse_event
from jaxsat.rare.stats import clopper_pearson, is_estimate

__all__ = [
    "RTA_PRESETS",
    "Event",
    "Perturb",
    "RareConfig",
    "RareResult",
    "load_rare_config",
    "parse_event",
    "run_rare",
    "run_mc",
    "run_ce",
    "run_search",
    "clopper_pearson",
    "is_estimate",
]
