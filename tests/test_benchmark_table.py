"""benchmarks/run.py's table (a pure function of the numbers): the header names the CPU,
cores and load; rows say their unit in words; peer columns only when a peer was measured."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run():
    spec = importlib.util.spec_from_file_location("bench_run", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # imports jax (already imported here) and nothing heavier
    return mod


HEAD = {
    "jaxsat": "0.1.0",
    "jax": "0.9.2",
    "devices": "2 cpu device(s)",
    "cpu": "AMD EPYC",
    "cores": 2,
    "load_start": 1.46,
    "load_end": 10.47,
    "date": "Dec 18 2026 17:34 UTC",
    "repeats": 3,
    "sections": {"env": 30.1, "sweep": 410.4},
    "total_s": 665.0,
    "skipped": [],
}


def _args(run, *argv):
    return run.build_parser().parse_args(list(argv))


def _res():
    return {
        "env_random_steps_per_s": 22_608_702.0,
        "env_steps_per_s": 2_360_494.0,
        "docking_steps_per_cpu_s": 9.5e6,
        "rta_solves_per_s": 64_783.0,
        "zoo_calls_per_cpu_s": 773_055.0,
        "sim_agent_s_per_s": 335_354.0,
        "cps_agent_s_per_s": 12_975.0,
        "sweep": {"runs": 2046, "cold_runs_per_min": 705.0, "warm_runs_per_min": 1079.0},
    }


def _table(text: str) -> list[list[str]]:
    return [
        [c.strip() for c in ln.strip("|").split("|")] for ln in text.splitlines() if ln[:1] == "|"
    ]


def test_without_peers_no_peer_columns_and_no_empty_cells(run):
    a = _args(run, "--no-training")
    text = run.render_table(
        {**HEAD, "skipped": ["training (--no-training)"]}, run.table_rows(_res(), a)
    )
    rows = _table(text)
    assert rows[0] == ["quantity", "jaxsat", "setting"]
    assert all(len(r) == 3 and all(r) for r in rows)  # every cell has data
    names = [r[0] for r in rows[2:]]
    assert not any("training" in n for n in names)  # not measured: left out, said in the header
    assert "not measured: training (--no-training)" in text
    head = text.splitlines()[0]
    assert "AMD EPYC, 2 cores" in head
    assert "load average (1 min) 1.5 at the start, 10.5 at the end" in head
    assert "env 30 s, sweep 410 s" in head and "Dec 18 2026" in head
    # units in words, the same names as the README's numbers table
    assert "RTA zoo explicit ASIF calls per CPU-second" in names
    assert "docking env steps per CPU-second, random actions" in names
    assert all(" per " in n for n in names)
    assert (
        dict((r[0], r[1]) for r in rows[2:])["RTA filter (RTAFilter) deputy solves per second"]
        == "64,783"
    )


def test_peer_columns_with_rate_and_ratio_and_a_failed_peer(run):
    a = _args(run, "--no-training")
    res = _res()
    res["peer_rta"] = {
        "status": "ok",
        "tool": "run-time-assurance 1.18.5",
        "python": "3.11.7",
        "rate": 1943.0,
        "cpu_rate": 2541.0,
    }
    res["peer_sas"] = {"status": "not measured: no Python 3.10 found"}
    rows = _table(run.render_table(HEAD, run.table_rows(res, a)))
    assert rows[0][3:] == ["peer tool", "peer rate", "jaxsat / peer"]
    by = {r[0]: r for r in rows[2:]}
    zoo = by["RTA zoo explicit ASIF calls per CPU-second"]
    assert (
        zoo[4] == "2,541" and zoo[5] == f"{773_055 / 2541:,.0f}x"
    )  # CPU-second against CPU-second
    assert "calls per CPU-second" in zoo[3]
    assert by["docking env steps per CPU-second, random actions"][3].startswith("not measured")
    assert by["SIM (J2) plant agent-seconds simulated per second"][3:] == ["", "", ""]


def test_training_failure_is_shown(run):
    a = _args(run)
    res = {**_res(), "train_steps_per_s": None, "train_error": "train.py failed"}
    by = {r[0]: r for r in _table(run.render_table(HEAD, run.table_rows(res, a)))[2:]}
    assert by["training env steps per second, steady"][1] == "failed: train.py failed"


def test_every_option_has_help_and_help_gives_durations(run):
    p = run.build_parser()
    for act in p._actions:
        if act.option_strings and act.dest != "help":
            assert act.help, act.option_strings
    text = p.format_help()
    assert "Expected duration" in text
    for section in ("env", "rta", "plants", "training", "sweep"):
        assert f"{section} " in text.split("Expected duration", 1)[1]
