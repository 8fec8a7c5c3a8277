"""Bounds before compute: working memory and loop counts of a job, refused with the number
and the limit before anything compiles.

Estimates (bytes), from XLA's memory analysis of the compiled runners (``evaluate.py``'s
programs measured at 64-256 runs: CW 77 B, SIM 1.7 KiB, CPS 31 KiB per run and agent) with a
factor-2 margin, plus the pairwise RTA rows:

- a batch of runs without a trajectory: runs x (A x RUN_AGENT_BYTES + A^2 x PAIR_BYTES);
- a trajectory (figures): 2 x runs x steps x A x TRAJ_BYTES (the device buffer and its host
  copy) on top;
- the host side of a sweep plan: runs x PLAN_RUN_BYTES + points x factors x POINT_BYTES.

Loop count: runs x agents x policy steps x plant substeps per tick (the longest run: every
waypoint task timing out) at most MAX_LOOP_COUNT per program call (a sweep chunk).
The memory limit is ``--max-memory`` (default: half of this machine's memory).
"""

from __future__ import annotations

import os
import re

from jaxsat.loop import horizon_steps

__all__ = [
    "MAX_LOOP_COUNT",
    "default_max_memory",
    "parse_memory",
    "format_bytes",
    "check_memory",
    "check_loop_count",
    "run_bytes",
    "trajectory_bytes",
]

RUN_AGENT_BYTES = 64 * 2**10  # per run and agent (CPS measured at 31 KiB)
PAIR_BYTES = 2**10  # per run and agent pair (the RTA's pairwise rows)
TRAJ_BYTES = 27 * 8  # per run, step and agent: 27 recorded values (jaxsat.tasks.waypoints)
PLAN_RUN_BYTES = 64  # per run of a sweep plan (ids, variants, keys, result rows)
BASELINE_TRIAL_BYTES = 256  # per training-baseline episode (key, summaries, chunk share)
POINT_BYTES = 128  # per design point and factor (Python values of the expansion)
#: agent-substeps per compiled call: ~1e12 is hours at CPU rates of 1e8 agent-substeps/s
MAX_LOOP_COUNT = 10**12

_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def default_max_memory() -> int:
    """Half of this machine's physical memory (bytes)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        total = 16 * 2**30
    return int(total // 2)


def parse_memory(text: str) -> int:
    """'8G', '512M', '1.5g', '1000000' -> bytes (>= 1 MiB); ValueError naming the flag."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([kmgtKMGT]?)(?:i?[bB])?\s*", str(text))
    if m is None:
        raise ValueError(f"--max-memory must be a size such as 8G, 512M or 1000000, got {text!r}")
    n = int(float(m.group(1)) * _UNITS[m.group(2).lower()])
    if n < 2**20:
        raise ValueError(f"--max-memory must be at least 1M, got {text!r} ({n} bytes)")
    return n


def format_bytes(n: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def run_bytes(runs: int, agents: int) -> int:
    """Working memory of `runs` runs of `agents` agents without a trajectory."""
    return int(runs) * (int(agents) * RUN_AGENT_BYTES + int(agents) ** 2 * PAIR_BYTES)


def trajectory_bytes(runs: int, steps: int, agents: int) -> int:
    """Memory of a recorded trajectory: device buffer and host copy."""
    return 2 * int(runs) * int(steps) * int(agents) * TRAJ_BYTES


def check_memory(what: str, need: int, limit: int, hint: str) -> None:
    """ValueError '<what> needs about N of working memory, more than the limit L: <hint>'."""
    if need > limit:
        raise ValueError(
            f"{what} needs about {format_bytes(need)} of working memory, more than the "
            f"--max-memory limit of {format_bytes(limit)}: {hint} (or raise --max-memory)"
        )


def check_loop_count(what: str, runs: int, agents: int, steps: int, substeps: int, hint: str):
    """ValueError when runs x agents x steps x substeps exceeds MAX_LOOP_COUNT."""
    n = int(runs) * int(agents) * int(steps) * int(substeps)
    if n > MAX_LOOP_COUNT:
        raise ValueError(
            f"{what} is up to {n:.3g} agent-substeps ({runs:,} runs x {agents:,} agents x "
            f"{steps:,} steps x {substeps:,} substeps), more than the {MAX_LOOP_COUNT:.0e} "
            f"one call may take: {hint}"
        )


def plant_substeps(plant) -> int:
    """Plant substeps per policy tick: the timing's, times a lab's, times an inner plant's."""
    n = 1
    timing = getattr(plant, "timing", None)
    if hasattr(timing, "n_new"):
        n *= int(timing.n_hold) + int(timing.n_new)
    sub = getattr(plant, "substeps", None)
    if isinstance(sub, int) and not isinstance(sub, bool):
        n *= sub
    inner = getattr(plant, "inner", None)
    if inner is not None:
        n *= plant_substeps(inner)
    return n


def check_scenario_job(scenario, plant, runs: int, figure_runs: int, max_memory: int, what: str):
    """Refuse `runs` runs of a scenario (and a trajectory of `figure_runs` runs, 0: none) that
    would exceed max_memory bytes or MAX_LOOP_COUNT, before anything compiles."""

    steps = horizon_steps(scenario.horizon_s, plant.dt)
    A = scenario.n_agents
    hint = "lower --runs" + (f" or the number of agents ({A:,})" if A > 2 else "")
    check_memory(what, run_bytes(runs, A), max_memory, hint)
    if figure_runs:
        need = run_bytes(figure_runs, A) + trajectory_bytes(figure_runs, steps, A)
        check_memory(
            f"the figure of {what} ({figure_runs} runs x {steps:,} steps recorded)",
            need,
            max_memory,
            "lower --figure-runs or waypoint_timeout, or pass --no-figures",
        )
    check_loop_count(
        what, runs, A, steps, plant_substeps(plant), "lower --runs or waypoint_timeout"
    )


def check_sweep_bounds(design, chunk_runs: int, max_memory: int | None) -> None:
    """A sweep's host plan (every run id and design point) and one chunk's working memory
    against max_memory (default: half of this machine's), before it is planned."""
    limit = default_max_memory() if max_memory is None else max_memory
    n_f = max(1, len(design.factor_names))
    host = design.n_runs * PLAN_RUN_BYTES + design.n_points * n_f * POINT_BYTES
    check_memory(
        f"sweep {design.name!r} ({design.n_runs:,} runs, {design.n_points:,} points)",
        host,
        limit,
        "fewer replicates or design points, or split the sweep",
    )
    agents = design.base_scenario().n_agents
    if "experiment" in design.factor_names:
        agents = max(agents, 2)
    runs = min(chunk_runs, design.n_runs)
    check_memory(f"a chunk of {runs:,} runs", run_bytes(runs, agents), limit, "lower --chunk")


def check_chunk_loops(groups, chunk_runs: int) -> None:
    """Every program's chunk within MAX_LOOP_COUNT (its longest run x its plant's substeps)."""
    for g in groups:
        plant = g.run(0)[0]
        check_loop_count(
            f"a chunk of program {g.key}",
            min(chunk_runs, len(g.run_ids)),
            g.scenario.n_agents,
            g.num_steps,
            plant_substeps(plant),
            "lower --chunk or waypoint_timeout",
        )
