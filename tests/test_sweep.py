"""Sweeps: design validation, expansion, deterministic run keys, kill/resume, chunk invariance."""

from __future__ import annotations

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsat.sharding import batch_mesh
from jaxsat.sweep import (
    FACTORS,
    SweepDesign,
    expand,
    load_design,
    plan,
    read_results,
    run_keys,
    run_sweep,
    summary_figure,
)


def pd_policy(obs):
    """Stand-in policy (PD on the training observation); module-level so jit caches are shared."""
    return jnp.clip(-20.0 * obs[..., :3] - 0.5 * obs[..., 3:], -1.0, 1.0)


# A cheap stochastic design: Exp 1 on the SIM plant with one RK4 substep per tick and timing
# jitter (so every run's key matters), 3 x 2 points x 4 replicates = 24 runs.
SMALL = {
    "name": "small",
    "scenario": "exp1",
    "seed": 7,
    "replicates": 4,
    "block": 8,
    "factors": {
        "plant": ["sim"],
        "substep": [1.0],
        "jitter": [0.3],
        "waypoint_scale": {"min": 0.8, "max": 1.2, "num": 3},
        "start_offset_z": [0.0, 40.0],
    },
}


@pytest.fixture(scope="module")
def small():
    return SweepDesign.from_dict(SMALL)


@pytest.fixture(scope="module")
def reference(small):
    """The uninterrupted sweep, in memory, on every device."""
    return run_sweep(small, pd_policy, None, chunk=8, progress=False)


# --- validation ----------------------------------------------------------------------------------
def _with(**kw):
    d = json.loads(json.dumps(SMALL))
    for k, v in kw.items():
        if k.startswith("f_"):
            d["factors"][k[2:]] = v
        else:
            d[k] = v
    return d


@pytest.mark.parametrize(
    "design, needle",
    [
        (_with(f_foo=[1.0]), "unknown sweep factor 'foo'"),
        (_with(f_r_c=[]), "'r_c': empty list"),
        (_with(f_v_c={"min": 4.0, "max": 2.0, "num": 3}), "'v_c': empty range"),
        (_with(f_r_c=["fifty"]), "'r_c': level 'fifty' is not a number"),
        (_with(f_rta=["yes"]), "'rta': level 'yes' is not true/false"),
        (_with(f_plant=["mars"]), "'plant': level 'mars'"),
        (_with(f_latency=[True]), "'latency': level True is not a number"),
        (_with(f_g0={"min": 0.1, "max": 0.2}), "'g0': a grid range needs num"),
        (_with(f_r_c=[40.0, 40.0]), "'r_c': repeated level"),
        (_with(f_jitter={"min": 0.0, "max": 0.1, "num": 2, "step": 1}), "'jitter': unknown key"),
        (_with(colour="red"), "unknown key(s) ['colour']"),
        (_with(design="random"), "needs samples"),
        (_with(replicates=0), "replicates must be an integer >= 1"),
        (_with(scenario="nowhere.toml"), "scenario 'nowhere.toml'"),
        # values that are well typed but out of the target's range name the factor too
        (_with(f_latency=[2.0]), "latency = 2.0"),
        (_with(f_rta=[True], f_r_c=[-5.0]), "r_c = -5.0"),
        (_with(f_start_offset_x=[190.0]), "start_offset_x = 190.0"),
        (_with(f_waypoint_scale=[0.0]), "waypoint_scale = 0.0"),
    ],
)
def test_bad_design_is_refused_naming_the_culprit(design, needle):
    with pytest.raises(ValueError) as e:
        plan(SweepDesign.from_dict(design))
    assert needle in str(e.value)


def test_bad_design_file_via_cli(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "evaluate", Path(__file__).parents[1] / "evaluate.py"
    )
    evaluate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(evaluate)

    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\n[factors]\nr_c = []\n')
    assert evaluate.main(["sweep", str(f)]) == 2
    assert "'r_c': empty list" in capsys.readouterr().err
    f.write_text("name = [unclosed\n")
    assert evaluate.main(["sweep", str(f)]) == 2
    assert "cannot parse" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", ["toml", "yaml", "json"])
def test_design_formats_agree(tmp_path, suffix):
    text = {
        "toml": 'name = "f"\nscenario = "exp2"\nreplicates = 2\n[factors]\n'
        "r_c = [40.0, 60.0]\nlatency = { min = 0.0, max = 0.2, num = 3 }\n",
        "yaml": "name: f\nscenario: exp2\nreplicates: 2\nfactors:\n  r_c: [40.0, 60.0]\n"
        "  latency: {min: 0.0, max: 0.2, num: 3}\n",
        "json": json.dumps(
            {
                "name": "f",
                "scenario": "exp2",
                "replicates": 2,
                "factors": {"r_c": [40.0, 60.0], "latency": {"min": 0.0, "max": 0.2, "num": 3}},
            }
        ),
    }[suffix]
    p = tmp_path / f"d.{suffix}"
    p.write_text(text)
    d = load_design(p)
    assert d.factor_names == ("r_c", "latency")
    assert dict(d.factors)["latency"].values == (0.0, 0.1, 0.2)
    assert d.n_runs == 2 * 3 * 2


def test_shipped_examples_are_valid():
    from pathlib import Path

    files = sorted((Path(__file__).parents[1] / "examples").glob("sweep_*.*"))
    assert files
    for f in files:
        assert plan(load_design(f))


# --- expansion and grouping --------------------------------------------------------------------
def test_grid_is_the_full_factorial_in_row_major_order(small):
    pts = expand(small)
    want = list(itertools.product((0.8, 1.0, 1.2), (0.0, 40.0)))
    got = list(zip(pts["waypoint_scale"], pts["start_offset_z"], strict=True))
    assert got == want
    groups = plan(small)
    assert len(groups) == 1  # geometry is a per-run input: one program
    ids = np.concatenate([g.run_ids for g in groups])
    assert np.array_equal(np.sort(ids), np.arange(small.n_runs))
    g = groups[0]
    # run 4 * 3 + r is point 3 = (scale 1.0, z offset 40): starts shifted, waypoints scaled
    base = small.base_scenario().arrays()
    i = int(np.nonzero(g.run_ids == 13)[0][0])
    assert np.allclose(g.start[i], base["start"] + [0.0, 0.0, 40.0])
    assert np.allclose(g.wps[i], base["waypoints"] * 1.0)
    j = int(np.nonzero(g.run_ids == 0)[0][0])
    assert np.allclose(g.wps[j], base["waypoints"] * 0.8)


def test_structural_factors_group_and_irrelevant_ones_do_not():
    d = SweepDesign.from_dict(
        {
            "name": "g",
            "scenario": "exp2",
            "factors": {
                "plant": ["cw", "sim"],
                "rta": [False, True],
                "latency": [0.0, 0.1],  # no effect on the synchronous CW plant
                "r_c": [40.0, 50.0],  # batched (and unused with the RTA off)
            },
        }
    )
    keys = {(g.key[1], g.key[2]): g for g in plan(d)}
    # cw x {off, on} (latency ignored) + sim x {off, on} x 2 latencies
    assert len(plan(d)) == 2 + 4
    assert keys[("cw", True)].rta_names == ("r_c",) and keys[("cw", False)].rta_names == ()
    assert len(keys[("cw", True)].run_ids) == 4  # 2 latencies x 2 r_c, one program


def test_random_design_is_seeded_and_in_range():
    spec = {
        "name": "r",
        "scenario": "exp2",
        "design": "random",
        "samples": 200,
        "factors": {
            "gamma3": {"min": 1e4, "max": 1e7, "log": True},
            "v_c": {"min": 2.0, "max": 4.0},
            "plant": ["sim", "cps"],
        },
    }
    a = expand(SweepDesign.from_dict({**spec, "seed": 1}))
    b = expand(SweepDesign.from_dict({**spec, "seed": 1}))
    c = expand(SweepDesign.from_dict({**spec, "seed": 2}))
    assert a == b and a != c
    g = np.log10(a["gamma3"])
    assert g.min() >= 4 and g.max() <= 7 and g.std() > 0.5  # spread over the decades
    assert 2.0 <= min(a["v_c"]) and max(a["v_c"]) <= 4.0
    assert set(a["plant"]) == {"sim", "cps"}


def test_run_keys_are_fold_in_of_seed_and_id():
    ids = np.array([0, 5, 123456])
    got = run_keys(9, ids)
    want = np.stack([np.asarray(jax.random.fold_in(jax.random.PRNGKey(9), i)) for i in ids])
    assert np.array_equal(got, want)


def test_every_factor_is_documented():
    from pathlib import Path

    doc = (Path(__file__).parents[1] / "docs" / "sweeps.md").read_text()
    for name in FACTORS:
        assert f"`{name}`" in doc, name


# --- running, resuming -----------------------------------------------------------------------
def test_reference_rows(reference, small):
    t = reference.to_pydict()
    assert t["run_id"] == list(range(small.n_runs))
    assert t["replicate"] == [i % 4 for i in range(small.n_runs)]
    assert all(v == 4 for v in t["targets_reached"])
    # jitter: replicates of one point differ; the z offset adds out-of-plane flight
    time_s = np.asarray(t["time_s"]).reshape(6, 4)
    assert np.all(time_s.std(axis=1) > 0)
    dist = np.asarray(t["distance_m"]).reshape(3, 2, 4).mean(axis=2)
    assert np.all(dist[1:, :] > dist[:-1, :])  # longer legs with a larger waypoint scale


def test_chunking_and_devices_do_not_change_results(small, reference):
    one = batch_mesh(jax.devices()[:1])
    other = run_sweep(small, pd_policy, None, chunk=24, mesh=one, progress=False)
    assert other.equals(reference)


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_interrupted_then_resumed_equals_uninterrupted(tmp_path, small, reference, fmt):
    out = tmp_path / f"s.{fmt}"
    part = run_sweep(small, pd_policy, out, chunk=8, progress=False, max_chunks=1)
    assert 0 < part.num_rows < small.n_runs
    if fmt == "csv":  # killed mid-write: a chunk only partly written, then a torn line
        lines = out.read_text().splitlines(keepends=True)
        out.write_text("".join(lines[:-3]) + lines[-3][: len(lines[-3]) // 2])
    full = run_sweep(small, pd_policy, out, chunk=8, progress=False)
    ids = full.column("run_id").to_pylist()
    assert ids == list(range(small.n_runs))  # every run, exactly once
    assert full.equals(reference.cast(full.schema))
    assert read_results(out).equals(full)
    again = run_sweep(small, pd_policy, out, progress=False)  # nothing left to do
    assert again.equals(full)


def test_resume_refuses_another_design(tmp_path, small):
    out = tmp_path / "s.parquet"
    run_sweep(small, pd_policy, out, chunk=8, progress=False, max_chunks=1)
    other = SweepDesign.from_dict({**SMALL, "seed": 8})
    with pytest.raises(ValueError, match="different sweep"):
        run_sweep(other, pd_policy, out, progress=False)


def test_summary_figure(tmp_path, small, reference):
    p = summary_figure(reference, small, tmp_path / "s.png")
    assert p.is_file() and p.stat().st_size > 10_000


@pytest.mark.slow
def test_batched_rta_gains_take_effect():
    """r_c and v_c as per-run inputs: each run keeps its own limits (an independent check on
    the metrics), and match a filter built with those constants."""
    from jaxsat.experiment import make_filter, run_scenario

    d = SweepDesign.from_dict(
        {
            "name": "rta",
            "scenario": "exp1",
            "factors": {"plant": ["cw"], "rta": [True], "r_c": [40.0, 70.0], "v_c": [2.0, 3.0]},
        }
    )
    t = run_sweep(d, pd_policy, None, progress=False).to_pydict()
    for r_c, v_c, dmin, vmax in zip(
        t["r_c"], t["v_c"], t["min_chief_distance_m"], t["max_speed"], strict=True
    ):
        assert r_c - 0.5 <= dmin < r_c + 10.0  # passes the chief at its own keep-out radius
        assert vmax <= v_c * 1.01
    sc = d.base_scenario().replace(plant="cw", rta=True)
    ref = run_scenario(sc, pd_policy, rta=make_filter(sc, r_c=70.0, v_c=3.0), runs=1)
    i = 3  # point (r_c 70, v_c 3)
    for m in ("time_s", "distance_m", "delta_v", "min_chief_distance_m", "max_speed"):
        assert np.isclose(t[m][i], ref[m][0], rtol=1e-9, atol=0), m
