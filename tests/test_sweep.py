"""Sweeps: design validation, expansion, deterministic run keys, kill/resume, chunk invariance."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
from pathlib import Path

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
        (_with(replicates=0), "replicates must be an integer in [1, 2,147,483,647], got 0"),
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


@pytest.fixture(scope="module")
def evaluate():
    """evaluate.py as a module (its ``main(argv)`` is the CLI)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "evaluate", Path(__file__).parents[1] / "evaluate.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bad_design_file_via_cli(tmp_path, capsys, evaluate):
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
    from jaxsat.sweep.inspection import InspectionSweep
    from jaxsat.sweep.tasks import TaskSweep
    from jaxsat.validation import read_mapping_file

    for f in files:
        doc = read_mapping_file(f, "sweep design")
        if doc.get("task") == "inspection":  # an inspection sweep (docs/inspection.md)
            assert InspectionSweep(doc).points()
        elif doc.get("task", "waypoint") != "waypoint":  # a task sweep (docs/sweeps.md)
            assert TaskSweep(doc).points()
        else:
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
    task = g.run(i)[2]
    assert np.allclose(task.start[:, :3], base["start"] + [0.0, 0.0, 40.0])
    assert np.allclose(task.waypoints, base["waypoints"] * 1.0)
    j = int(np.nonzero(g.run_ids == 0)[0][0])
    assert np.allclose(g.run(j)[2].waypoints, base["waypoints"] * 0.8)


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
    on, off = keys[("cw", True)], keys[("cw", False)]
    assert {float(on.run(i)[1].params.r_c) for i in range(4)} == {40.0, 50.0}  # per-run data
    assert off.run(0)[1] is None  # no filter with the RTA off
    assert len(on.run_ids) == 4  # 2 latencies x 2 r_c, one program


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


# --- the CLI: exit status and the summary figure of degenerate tables (issue 20) --------------
# The CW plant is deterministic, so replicates without a varying factor give (numerically)
# constant metrics: the case whose histogram ended the command with exit 2. Every CLI run
# below has the same block shape and the stand-in policy, so they share one compiled program.
CONC_TOML = 'name = "conc"\nscenario = "exp1"\nreplicates = {r}\n[factors]\nplant = "cw"\n'


def _cli(evaluate, tmp, name, replicates, policy=pd_policy, patch=None):
    """``evaluate.py sweep`` on the CONC design -> (exit status, stdout, stderr, out path)."""
    from jaxsat.training import checkpoints

    f = tmp / f"{name}.toml"
    f.write_text(CONC_TOML.format(r=replicates))
    out = tmp / f"{name}.parquet"
    so, se = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checkpoints, "load_policy", lambda path=None, **kw: policy)
        if patch is not None:
            patch(mp)
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            rc = evaluate.main(["sweep", str(f), "--out", str(out)])
    return rc, so.getvalue(), se.getvalue(), out


def _cli_lines(err: str) -> list[str]:
    """The CLI's own messages on stderr (not the header or progress lines)."""
    return [ln for ln in err.splitlines() if ln.startswith("evaluate.py:")]


@pytest.fixture(scope="module")
def conc(evaluate, tmp_path_factory):
    return _cli(evaluate, tmp_path_factory.mktemp("conc"), "conc", 4)


def test_constant_metrics_sweep_exits_0_with_its_figure(conc):
    rc, out, err, path = conc
    t = read_results(path)
    assert t.column("run_id").to_pylist() == [0, 1, 2, 3]
    for m in ("targets_reached", "time_s", "distance_m", "delta_v", "max_speed"):
        v = np.asarray(t.column(m))
        assert np.ptp(v) <= 1e-9 * max(1.0, abs(v[0])), m  # the case under test: no spread
    assert rc == 0, err
    assert _cli_lines(err) == []
    fig = path.with_name("conc_summary.png")
    assert f"wrote {fig}" in out and fig.stat().st_size > 10_000
    # the summary: statistics over the finite values, with the number of runs they are over
    assert "(4 runs)" in out.split("time_s:")[1].splitlines()[0]
    assert "min_separation_m: no finite value (4 inf) (not applicable)" in out


def test_one_run_sweep_exits_0_with_its_figure(evaluate, tmp_path):
    rc, out, err, path = _cli(evaluate, tmp_path, "one", 1)
    assert rc == 0, err
    assert _cli_lines(err) == []
    assert read_results(path).num_rows == 1
    assert "1 run in" in out and "(1 run)" in out
    assert path.with_name("one_summary.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "exc",
    [
        ValueError("Too many bins for data range. Cannot create 30 finite-sized bins."),
        RuntimeError("no\ndisplay"),
    ],
)
def test_figure_failure_after_a_complete_table_warns_once_and_exits_0(evaluate, tmp_path, exc):
    import jaxsat.cli.sweep as cli

    seen = []

    def broken(table, design, path):
        seen.append(table.num_rows)
        raise exc

    rc, out, err, path = _cli(
        evaluate, tmp_path, "conc", 4, patch=lambda mp: mp.setattr(cli, "summary_figure", broken)
    )
    assert seen == [4]  # drawn (and failed) after the whole table was there
    assert rc == 0, err
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())
    assert _cli_lines(err) == [f"evaluate.py: warning: summary figure not written: {reason}"]
    assert read_results(path).column("run_id").to_pylist() == [0, 1, 2, 3]
    assert "wrote" not in out and not path.with_name("conc_summary.png").exists()


def test_summary_figure_of_a_spread_below_bin_resolution(tmp_path, conc):
    """Values a few ulps apart (what replicates of a deterministic plant give): a histogram
    of them cannot have 30 finite-sized bins; the figure shows a marker instead."""
    import pyarrow as pa

    t = read_results(conc[3])
    v = 15.943377360388274 + np.arange(t.num_rows) * 3.6e-15
    with pytest.raises(ValueError, match="Too many bins"):
        np.histogram(v, bins=30)
    t = t.set_column(t.column_names.index("time_s"), "time_s", pa.array(v))
    d = SweepDesign.from_dict({"name": "ulp", "scenario": "exp1", "factors": {"plant": "cw"}})
    p = summary_figure(t, d, tmp_path / "ulp.png")
    assert p.is_file() and p.stat().st_size > 10_000


def test_non_finite_results_exit_3_naming_the_metric(evaluate, tmp_path):
    def nan_policy(obs):
        return pd_policy(obs) * jnp.nan

    rc, out, err, path = _cli(evaluate, tmp_path, "nan", 1, policy=nan_policy)
    assert rc == 3
    assert read_results(path).num_rows == 1  # the table is kept
    (line,) = _cli_lines(err)
    assert line.startswith("evaluate.py: error: non-finite results")
    assert "delta_v in 1/1 runs" in line and "max_speed in 1/1 runs" in line


def test_interrupted_sweep_exits_130_saying_how_to_resume(evaluate, tmp_path):
    import jaxsat.cli.sweep as cli

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    rc, out, err, path = _cli(
        evaluate, tmp_path, "int", 4, patch=lambda mp: mp.setattr(cli, "run_sweep", interrupted)
    )
    assert rc == 130
    (line,) = _cli_lines(err)
    assert "interrupted" in line and "resume" in line


def test_docs_reading_snippet_runs_on_a_real_table(tmp_path, monkeypatch, capsys, conc):
    """docs/sweeps.md's Python block that reads a sweep table, as written, on a real CSV
    table at the path it names (``results/small.csv``): the CONC design (its program is
    compiled already), written by the CSV store."""
    import re

    doc = (Path(__file__).parents[1] / "docs" / "sweeps.md").read_text()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", doc, re.S) if "read_results" in b]
    f = tmp_path / "conc.toml"
    f.write_text(CONC_TOML.format(r=4))
    (tmp_path / "results").mkdir()
    t = run_sweep(load_design(f), pd_policy, tmp_path / "results" / "small.csv", progress=False)
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    exec(compile(block, "docs/sweeps.md", "exec"), {})
    mean = np.mean(t.column("time_s").to_numpy())
    assert capsys.readouterr().out.splitlines() == [f"cw: 4 runs, mean time {mean:.1f} s"]
