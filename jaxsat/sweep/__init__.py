"""Monte Carlo factor sweeps: a design file -> batched array programs -> one table row per run.

    python evaluate.py sweep examples/sweep_exp3.toml [--out results/x.parquet] [--chunk N]

    design = load_design("examples/sweep_exp3.toml")
    table = run_sweep(design, jaxsat.load_policy(), "results/exp3.parquet")   # pyarrow.Table

A design (TOML, YAML or JSON; format in docs/sweeps.md) names a base scenario, a seed, the
replicates per design point, a grid (full factorial) or random design, and factors with their
levels. Every run has a deterministic id ``point * replicates + replicate`` and its own PRNG key
``fold_in(PRNGKey(seed), run_id)``, so results do not depend on chunking, on resuming or on the
number of devices.

Factors that change a program's structure (base experiment, plant, RTA on/off and its remedies,
plant timing, lab noise, waypoint timeout) group runs into separate compiled programs; geometry
(start offsets, waypoint scale, acceptance radius) and the RTA's numeric gains (r_c, v_c, a_c,
g0, g1, g2, gamma3, beta) are per-run array inputs of one program. A group's runs are cut into
fixed-size blocks (working memory is one block per device) and blocks into chunks (the unit of
progress and of writing); chunk blocks are split over every device (``jaxsat.sharding``).

Output: ``*.parquet`` is a directory of one Parquet file per chunk (``pyarrow.parquet.read_table``
reads it whole), ``*.csv`` one CSV file appended chunk by chunk; a manifest beside it records
the design. Re-running the same design into the same output skips every run already written:
after a kill the final table holds every run exactly once, bit-identical to an uninterrupted run.

Modules: ``design`` (factors, levels, the design and its points), ``plan`` (runs grouped into
programs, their plants), ``program`` (the batched chunk program, run keys, block layout),
``store`` (Parquet/CSV tables and their manifest), ``progress``, ``run`` (``run_sweep``),
``figure`` (``summary_figure``); the command ``evaluate.py sweep`` is ``jaxsat.cli.sweep``.
"""

from __future__ import annotations

from jaxsat.sweep.design import (
    DEFAULT_BLOCK,
    DEFAULT_CHUNK,
    FACTORS,
    Factor,
    Levels,
    SweepDesign,
    expand,
    load_design,
)
from jaxsat.sweep.figure import summary_figure
from jaxsat.sweep.plan import Group, plan
from jaxsat.sweep.program import run_keys
from jaxsat.sweep.progress import Progress
from jaxsat.sweep.run import run_sweep
from jaxsat.sweep.store import MANIFEST_FORMAT, CSVStore, ParquetStore, read_results

__all__ = [
    "FACTORS",
    "Factor",
    "SweepDesign",
    "load_design",
    "expand",
    "plan",
    "run_sweep",
    "read_results",
    "summary_figure",
    # also importable from here
    "DEFAULT_BLOCK",
    "DEFAULT_CHUNK",
    "MANIFEST_FORMAT",
    "Levels",
    "Group",
    "run_keys",
    "Progress",
    "ParquetStore",
    "CSVStore",
]
