"""Sweeps on the closed-loop core: the registry's plants, parameters as data (one program)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxsat.sweep import FACTORS, SweepDesign, plan, run_sweep
from jaxsat.sweep.program import _chunk_program
from tests.test_sweep import pd_policy


def _design(factors, scenario="exp1", replicates=2, name="d"):
    return SweepDesign.from_dict(
        {"name": name, "scenario": scenario, "replicates": replicates, "factors": factors}
    )


def test_factor_table_is_derived_from_the_config_fields():
    from jaxsat.dynamics.quadrotor import GustParams
    from jaxsat.params import data_fields, static_fields
    from jaxsat.rta import RTAParams

    for f in ("r_c", "v_c", "g0", "gamma3", "beta", "active_tol", "mass", "dt"):
        assert FACTORS[f].batched and f in data_fields(RTAParams)
    for f in ("roundabout", "discrete_speed"):
        assert not FACTORS[f].batched and f in static_fields(RTAParams)
    for f in ("sigma_h", "sigma_v", "tau"):
        assert FACTORS[f"gust_{f}"].batched and f in data_fields(GustParams)
    assert not FACTORS["mocap_latency"].batched  # a whole number of lab samples: structure
    assert FACTORS["waypoint_timeout"].batched
    # data that also sets derived static values: the substep counts, the exact CW matrices
    assert FACTORS["jitter"].role == FACTORS["latency"].role == "grouped"
    assert FACTORS["cw_n"].role == FACTORS["cw_mass"].role == "structure"
    for f in ("mass", "mu", "r_e", "j2"):  # the J2 plant's own numbers, by field name
        assert FACTORS[f"j2_{f}"].batched


def test_plant_factors_apply_wherever_their_class_sits():
    from jaxsat.plants import CPSPlant, J2Plant, NoisyPlant
    from jaxsat.sweep.factors import plant_path

    assert plant_path(FACTORS["jitter"], J2Plant()) == "timing.jitter"
    assert plant_path(FACTORS["jitter"], CPSPlant(inner=J2Plant())) == "inner.timing.jitter"
    assert plant_path(FACTORS["j2_mu"], NoisyPlant(inner=J2Plant())) == "inner.mu"
    assert plant_path(FACTORS["gust_tau"], J2Plant()) is None  # no lab in the SIM plant


@pytest.mark.parametrize(
    "factors, programs",
    [
        # formerly one program per level ("separate"), now data: one program
        ({"plant": ["sim"], "jitter": [0.05, 0.1], "waypoint_timeout": [400.0, 500.0]}, 1),
        (
            {"plant": ["cps"], "gust_sigma_h": [0.02, 0.04, 0.08], "mocap_noise_std": [1e-4, 2e-4]},
            1,
        ),
        ({"plant": ["sim"], "orbit_inc_deg": [30.0, 51.6, 97.0], "j2_j2": [0.0, 1.08e-3]}, 1),
        ({"plant": ["cps"], "j2_mu": [3.986e14, 3.9861e14], "quad_kp_h": [5.0, 6.5]}, 1),
        # the CW matrices are compile-time constants (bit-identical results): n groups
        ({"plant": ["cw"], "cw_n": [1.0e-3, 1.1e-3]}, 2),
        # structure still splits: a latency of 0 has no hold substep; capture latency in samples
        ({"plant": ["sim"], "latency": [0.0, 0.1]}, 2),
        ({"plant": ["cps"], "mocap_latency": [0.01, 0.02]}, 2),
        ({"plant": ["sim"], "rta": [True], "roundabout": [True, False], "r_c": [40.0, 60.0]}, 2),
    ],
)
def test_data_factors_share_one_program(factors, programs):
    assert len(plan(_design(factors))) == programs


def test_a_formerly_separate_factor_runs_as_one_compiled_program():
    # jitter and the waypoint timeout were "separate" (recompiling) factors before; these
    # jitters need the same substep counts per tick (n_new = ceil((1 + jitter - 0.1) / 1) = 1)
    d = _design(
        {
            "plant": ["sim"],
            "substep": [1.0],
            "jitter": [0.02, 0.1],
            "waypoint_timeout": [300.0, 500.0],
        },
        replicates=3,
    )
    assert len(plan(d)) == 1
    before = _chunk_program._cache_size()
    t = run_sweep(d, pd_policy, progress=False).to_pydict()
    assert _chunk_program._cache_size() - before == 1
    assert t["run_id"] == list(range(12))
    time_s = np.asarray(t["time_s"]).reshape(4, 3)
    assert np.all(time_s.std(axis=1) > 0)  # every replicate its own jitter draws
    # the jitter value reaches the plant: the wider jitter spreads the tour time more
    assert time_s[2:].std() > time_s[:2].std()


def test_sim_sweep_replicates_match_the_scenario_runner():
    """A sweep's `sim` is the registry's LINCS SIM preset, the one evaluate.py runs."""
    import jaxsat
    from jaxsat.experiment import run_scenario
    from jaxsat.scenarios import experiment

    policy = jaxsat.load_policy()
    t = run_sweep(_design({"plant": ["sim"]}, replicates=4), policy, progress=False).to_pydict()
    times = np.asarray(t["time_s"])
    assert np.unique(times).size == 4  # timing jitter: four distinct runs
    ref = run_scenario(experiment("exp1", "sim"), policy, runs=8, seed=0)["time_s"]
    assert abs(times.mean() - ref.mean()) < 1.0, (times, ref)


def test_a_second_writer_of_one_output_is_refused_and_a_dead_ones_lock_taken_over(tmp_path):
    import os
    import subprocess
    import sys

    from jaxsat.sweep.store import CSVStore

    d = _design({"plant": ["cw"]}, replicates=1)
    out = tmp_path / "t.csv"
    holder = CSVStore(out, {"columns": ["run_id"], "chunk": 1}).open()
    with pytest.raises(ValueError, match=f"pid {os.getpid()}"):
        run_sweep(d, pd_policy, out, progress=False)
    holder.close()
    # a process that took the lock and died: the kernel dropped it, the next writer takes over
    code = (
        "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, b'999999'); os._exit(0)"
    )
    out2 = tmp_path / "u.csv"
    subprocess.run([sys.executable, "-c", code, str(out2) + ".lock"], check=True)
    assert (tmp_path / "u.csv.lock").read_text() == "999999"
    assert run_sweep(d, pd_policy, out2, progress=False).num_rows == 1  # taken over
    assert not (tmp_path / "u.csv.lock").exists()  # and removed at the clean exit
