"""Hardening (issue 14): every bad input refused before compute with one named line (exit 2),
bounds before compute, locked and fault-tolerant outputs, validated checkpoints and policies,
validated env/gym starts. Most checks fail before anything compiles; the sweeps that do
compute share the CW plant and small blocks."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from jaxsat.cli import evaluate  # noqa: E402
from jaxsat.scenarios import load_scenario  # noqa: E402
from jaxsat.sweep import SweepDesign, load_design, read_results, run_sweep  # noqa: E402
from jaxsat.validation import InputError, check_points, check_vector  # noqa: E402


def pd_policy(obs):
    """Stand-in policy (module level: jit caches are shared)."""
    return jnp.clip(-20.0 * obs[..., :3] - 0.5 * obs[..., 3:], -1.0, 1.0)


def _eval(argv, policy=None):
    """evaluate.main in-process -> (exit status, stdout, stderr lines)."""
    from jaxsat.training import checkpoints

    so, se = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        if policy is not None:
            mp.setattr(checkpoints, "load_policy", lambda path=None, **kw: policy)
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            try:
                rc = evaluate.main(argv)
            except SystemExit as e:  # argparse
                rc = e.code
    return rc, so.getvalue(), [ln for ln in se.getvalue().splitlines() if ln.strip()]


AGENT = {"start": [-200, 0, 0], "waypoints": [[300, 0, 0]]}


def _scenario(**kw):
    d = {"name": "p", "plant": "cw", "agents": [dict(AGENT)]}
    for k, v in kw.items():
        if k.startswith("a_"):
            d["agents"][0][k[2:]] = v
        else:
            d[k] = v
    return d


# --- 1. strict types, named errors --------------------------------------------------------
@pytest.mark.parametrize(
    "doc, needle",
    [
        (_scenario(agents=5), "agents must be a non-empty list"),
        (_scenario(agents=None), "agents must be a non-empty list"),
        (_scenario(a_waypoints=[300, 0, 0]), "waypoints must be a non-empty list of [x, y, z]"),
        (_scenario(a_start=None), "start must be real numbers of shape (3,)"),
        (_scenario(a_start=["-200", 0, 0]), "'-200' (a str, not a number)"),
        (_scenario(a_start=[True, 0, 0]), "True (a bool, not a number)"),
        (_scenario(a_start=[10**401, 0, 0]), "an out-of-range integer"),
        (_scenario(a_emulated="false"), "emulated must be true or false, got 'false'"),
        (_scenario(a_emulated="no"), "emulated must be true or false, got 'no'"),
        (_scenario(rta="yes"), "rta must be true or false"),
        (_scenario(name=5), "name must be a non-empty string"),
        (_scenario(waypoint_timeout=True), "waypoint_timeout must be a finite number"),
        (
            _scenario(waypoint_timeout=1e12),
            "waypoint_timeout must be a finite number in (0, 8e+06]",
        ),
        (_scenario(position_bound=1e300), "position_bound must be a finite number in (0, 100000]"),
        (_scenario(rta_params={"r_c": 1e300}), "RTAParams.r_c must be a finite number in (0, 1"),
        (_scenario(rta_params={"r_c": -5.0}), "RTAParams.r_c"),  # the RTA is off: still checked
        (
            _scenario(rta_params={"v_c": 1e300}),
            "RTAParams.v_c must be a finite number in (0, 1000]",
        ),
        (_scenario(a_start_velocity=[0, "1", 0]), "start_velocity must be real numbers"),
    ],
)
def test_scenario_files_are_typed_strictly_and_errors_name_the_file(tmp_path, doc, needle):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert needle in msg and str(f) in msg and "\n" not in msg
    assert len(msg) < 400


def test_a_yaml_no_and_a_toml_string_are_not_booleans(tmp_path):
    y = tmp_path / "s.yaml"
    y.write_text(
        "name: p\nagents:\n  - start: [-200, 0, 0]\n    waypoints: [[300, 0, 0]]\n"
        '    emulated: "no"\n'
    )
    with pytest.raises(InputError, match="emulated must be true or false"):
        load_scenario(y)
    t = tmp_path / "s.toml"
    t.write_text(
        'name = "p"\n[[agents]]\nstart = [-200, 0, 0]\nwaypoints = [[300, 0, 0]]\n'
        "emulated = false\n"
    )
    assert load_scenario(t).agents[0].emulated is False


def test_check_vector_never_converts_bools_or_strings():
    assert check_vector("o", "v", [1, 2.5, np.float32(3)], (3,)).dtype == np.float64
    for bad in ([1, "2", 3], [1, True, 3], np.array(["1", "2", "3"]), [1, None, 3]):
        with pytest.raises(ValueError, match="o.v must be real numbers"):
            check_vector("o", "v", bad, (3,))


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--seed", "8589934592"], "--seed must be an integer in [0, 2^32 - 1]"),
        (["--seed", "-1"], "--seed must be an integer in [0, 2^32 - 1]"),
        (["--runs", "2.5"], "--runs must be an integer >= 1"),
        (["--max-memory", "lots"], "--max-memory must be a size such as 8G"),
        (["scenario", "nowhere.toml"], "scenario file nowhere.toml not found"),
    ],
)
def test_bad_flags_exit_2_with_one_line_before_any_output(tmp_path, argv, needle):
    out = tmp_path / "o"
    rc, _, err = _eval([*argv, "--out", str(out)])
    assert rc == 2 and needle in err[-1], err
    assert not out.exists()  # nothing written (the seed used to fail after the manifest)


def test_a_bad_file_exits_2_with_one_line_and_no_traceback(tmp_path):
    """The real process: exit 2, one stderr line naming the file and the field."""
    f = tmp_path / "s.json"
    f.write_text(json.dumps(_scenario(agents=[{"start": [-200, 0, 0]}])))
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "evaluate.py"),
            "scenario",
            str(f),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert str(f) in lines[0] and "agent 1 needs 'start' and 'waypoints'" in lines[0]


@pytest.mark.parametrize(
    "factors, needle",
    [
        ({"plant": ["cw"], "latency": [5.0]}, "Timing.latency must be a finite number in [0, 1]"),
        ({"rta": [False], "r_c": [-5.0]}, "RTAParams.r_c must be a finite number in (0, 100000]"),
        ({"r_c": [1e300]}, "RTAParams.r_c must be a finite number in (0, 100000]"),
        ({"substep": [1e-9]}, "more than the 10,000 a tick may take"),
        ({"g0": [True]}, "level True is not a number"),
        ({"rta": ["false"]}, "level 'false' is not true/false"),
        ({"acceptance_radius": {"min": 5, "max": 50, "num": 10**8}}, "a grid of 100,000,000"),
    ],
)
def test_every_factor_value_is_validated_whether_or_not_it_applies(tmp_path, factors, needle):
    from jaxsat.sweep.plan import plan

    f = tmp_path / "d.json"
    f.write_text(json.dumps({"name": "d", "scenario": "exp1", "factors": factors}))
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=None) as e:
        plan(load_design(f))
    assert needle in str(e.value), str(e.value)
    assert time.perf_counter() - t0 < 10.0


def test_design_sizes_and_seeds_are_bounded():
    base = {"name": "d", "scenario": "exp1"}
    for extra, needle in (
        ({"seed": 2**33}, "seed must be an integer in [0, 4,294,967,295]"),
        ({"replicates": 2.0}, "replicates must be an integer"),
        (
            {"design": "random", "samples": 10**9, "factors": {"r_c": {"min": 40, "max": 60}}},
            "samples must be an integer in [1, 1,000,000]",
        ),
    ):
        with pytest.raises(ValueError, match=None) as e:
            SweepDesign.from_dict({**base, **extra})
        assert needle in str(e.value), str(e.value)


# --- 2. bounds before compute -------------------------------------------------------------
def test_memory_and_loop_bounds_refuse_with_the_number_and_the_limit(tmp_path):
    from jaxsat.bounds import check_sweep_bounds, parse_memory

    assert parse_memory("8G") == 8 * 2**30 and parse_memory("512M") == 512 * 2**20
    rc, _, err = _eval(["--runs", "1000000000", "--out", str(tmp_path / "o")])
    assert rc == 2 and "needs about" in err[-1] and "--max-memory limit" in err[-1]
    assert "lower --runs" in err[-1] and not (tmp_path / "o").exists()
    # the figure's trajectory of a long horizon (the scan has no early exit)
    f = tmp_path / "s.json"
    f.write_text(json.dumps(_scenario(waypoint_timeout=5e6)))
    rc, _, err = _eval(
        ["scenario", str(f), "--figure", str(tmp_path / "f.png"), "--out", str(tmp_path / "o2")]
    )
    assert rc == 2 and "figure" in err[-1] and "--no-figures" in err[-1], err
    d = SweepDesign.from_dict({"name": "d", "scenario": "exp1", "replicates": 10**9})
    with pytest.raises(ValueError, match="1,000,000,000 runs.*--max-memory limit of 1 GiB"):
        check_sweep_bounds(d, 2048, 2**30)


def test_large_validation_is_vectorized():
    rng = np.random.default_rng(0)
    pts = np.concatenate([np.zeros((1, 3)), rng.uniform(-9e3, 9e3, (10_000, 3))])
    t0 = time.perf_counter()
    hit = check_points(pts, 1.0)
    assert time.perf_counter() - t0 < 10.0
    assert hit is None or hit[2] < 1.0
    pts[5000] = pts[17] + [0.5, 0, 0]
    i, j, dist = check_points(pts, 1.0)
    assert (i, j) == (17, 5000) and abs(dist - 0.5) < 1e-9


def test_rta_ranges_are_what_the_filter_computes():
    """The ends of RTAParams' ranges run the QP without a fault; beyond them is refused."""
    import jax

    from jaxsat.constants import MAX_HILL_RANGE
    from jaxsat.rta import RTAFilter, RTAParams
    from jaxsat.rta.barriers import RTA_LIMIT

    n = 0.0011
    for kw in ({"r_c": MAX_HILL_RANGE}, {"v_c": RTA_LIMIT}, {"g0": RTA_LIMIT, "g1": RTA_LIMIT}):
        filt = RTAFilter(RTAParams(**kw))
        x = 1.2 * MAX_HILL_RANGE if "r_c" in kw else 200.0
        meas = jnp.array([[x, 0, 0, -1.0, 0, 0], [-x, 10.0, 0, 1.0, 0, 0]], jnp.float64)
        thrust, info = jax.jit(filt.__call__, static_argnums=3)(
            meas, jnp.zeros((2, 3)), jnp.array([[-1.0, 0, 0], [1.0, 0, 0]]), n
        )
        assert np.all(np.isfinite(np.asarray(thrust))), kw
        assert not np.any(np.asarray(info.fault)), kw
    for kw in ({"r_c": 1e300}, {"v_c": 1e300}, {"r_c": MAX_HILL_RANGE * 1.01}):
        with pytest.raises(ValueError, match="RTAParams"):
            RTAParams(**kw)


# --- 3. outputs ---------------------------------------------------------------------------
SWEEP_TOML = (
    'name = "two"\nscenario = "exp1"\nreplicates = 32\nblock = 8\n[factors]\nplant = "cw"\n'
)


def test_two_concurrent_sweeps_on_one_output(tmp_path):
    """Two real processes: the second is refused with the first's pid; the table holds every
    run id of the design exactly once."""
    design = tmp_path / "two.toml"
    design.write_text(SWEEP_TOML)
    out = tmp_path / "two.csv"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    cmd = [
        sys.executable,
        str(ROOT / "evaluate.py"),
        "sweep",
        str(design),
        "--out",
        str(out),
        "--chunk",
        "8",
    ]
    a = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lock = Path(str(out) + ".lock")
    t0 = time.time()
    while not (lock.is_file() and lock.read_text().strip() == str(a.pid)):
        assert a.poll() is None and time.time() - t0 < 120, "first sweep never took the lock"
        time.sleep(0.05)
    os.kill(a.pid, signal.SIGSTOP)  # holds the lock while the second one starts
    try:
        b = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    finally:
        os.kill(a.pid, signal.SIGCONT)
    _, a_err = a.communicate(timeout=300)
    lines = [ln for ln in b.stderr.splitlines() if ln.strip()]
    assert b.returncode == 2 and f"pid {a.pid}" in lines[-1], b.stderr
    assert a.returncode == 0, a_err[-2000:]
    ids = read_results(out).column("run_id").to_pylist()
    assert sorted(ids) == list(range(32))  # every run id once


@pytest.fixture(scope="module")
def cw_design():
    return SweepDesign.from_dict(
        {
            "name": "s",
            "scenario": "exp1",
            "replicates": 16,
            "block": 8,
            "factors": {"plant": ["cw"], "acceptance_radius": [10.0, 15.0]},
        }
    )


def test_failed_writes_keep_rows_and_leave_nothing_that_blocks(tmp_path, cw_design, monkeypatch):
    from jaxsat.sweep import store

    out = tmp_path / "t.csv"
    # disk full while writing the manifest: a named error, nothing left behind
    real_write = Path.write_text

    def full(self, *a, **k):
        if self.name.endswith(".sweep.json.tmp"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, *a, **k)

    with monkeypatch.context() as mp:
        mp.setattr(Path, "write_text", full)
        with pytest.raises(OSError, match="No space left on device"):
            run_sweep(cw_design, pd_policy, out, chunk=8, progress=False)
    assert not out.exists() and not Path(str(out) + ".sweep.json").exists()
    # a header-only CSV (left by an older version) does not block either
    out.write_text(",".join(store._columns(cw_design)) + "\n")
    # disk full at the second chunk: the chunk before is kept, the rerun completes
    calls = {"n": 0}
    real = store.CSVStore.write

    def second_fails(self, table, seq):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, table, seq)

    with monkeypatch.context() as mp:
        mp.setattr(store.CSVStore, "write", second_fails)
        with pytest.raises(OSError) as e:
            run_sweep(cw_design, pd_policy, out, chunk=8, progress=False)
    kept = sorted(read_results(out).column("run_id").to_pylist())
    assert 0 < len(kept) < 32 and kept == list(range(len(kept)))
    assert f"the {len(kept)} runs written before are kept" in str(e.value)
    t = run_sweep(cw_design, pd_policy, out, chunk=8, progress=False)
    assert sorted(t.column("run_id").to_pylist()) == list(range(32))


def test_read_only_output_is_a_named_error(tmp_path, cw_design):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    immutable = subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode == 0
    try:
        if os.geteuid() == 0 and not immutable:
            pytest.skip("root ignores permissions and chattr is unavailable")
        with pytest.raises(OSError, match="ro"):
            run_sweep(cw_design, pd_policy, ro / "t.csv", chunk=8, progress=False)
        from jaxsat.cli.output import OutputError, check_file_target

        with pytest.raises(OutputError, match="--json: cannot write in"):
            check_file_target(ro / "sub" / "r.json", False)  # refused before anything runs
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(ro)], check=True)


def test_parquet_ignores_foreign_files_and_csv_reads_back_with_parquet_types(tmp_path, cw_design):
    pq_out, csv_out = tmp_path / "t.parquet", tmp_path / "t.csv"
    a = run_sweep(cw_design, pd_policy, pq_out, chunk=16, progress=False)
    (pq_out / "notes.txt").write_text("a stray file")
    shutil.copy(pq_out / "part-000000.parquet", pq_out / "backup.parquet")
    a2 = read_results(pq_out)
    b = run_sweep(cw_design, pd_policy, csv_out, chunk=16, progress=False)
    assert a2.num_rows == a.num_rows == 32
    assert a2.schema.equals(a.schema) and b.schema.equals(a.schema), (a.schema, b.schema)
    assert b.column("acceptance_radius").type == a.column("acceptance_radius").type  # float64


# --- 4. checkpoints and policies ----------------------------------------------------------
def _policy_copy(tmp_path, how):
    from jaxsat.training.checkpoints import SHIPPED_POLICY_DIR

    dest = tmp_path / how
    shutil.copytree(SHIPPED_POLICY_DIR, dest)
    meta = json.loads((dest / "policy.json").read_text())
    if how == "hidden":
        meta["network"]["policy_hidden"] = [32, 32]
    elif how == "action4":
        meta["network"]["action_size"] = 4
    elif how == "nan":
        with np.load(dest / "params.npz") as z:
            arrs = {k: z[k].copy() for k in z.files}
        arrs["policy/params/hidden_1/kernel"][3, 3] = np.nan
        np.savez(dest / "params.npz", **arrs)
    if how == "nanjson":
        (dest / "policy.json").write_text(json.dumps(meta).replace("}", ', "x": NaN}', 1))
    else:
        (dest / "policy.json").write_text(json.dumps(meta))
    return dest


@pytest.mark.parametrize(
    "how, needle",
    [
        ("hidden", "policy.json's network needs (6, 32)"),
        ("action4", "maps 6 observations to 3 actions"),
        ("nan", "hidden_1/kernel holds 1 non-finite"),
        ("nanjson", "NaN is not JSON"),
    ],
)
def test_a_policy_is_validated_at_load(tmp_path, how, needle):
    from jaxsat.training.checkpoints import CheckpointError, load_policy

    with pytest.raises(CheckpointError) as e:
        load_policy(_policy_copy(tmp_path, how))
    assert needle in str(e.value) and how in str(e.value)


def test_controller_constants_are_typed_strictly():
    from jaxsat.policy import ControllerConstants

    assert ControllerConstants.of({"f_c": 2}).f_c == 2.0
    for bad in ({"f_c": "2"}, {"mass": True}, {"dt": float("nan")}, {"obs_position_scale": -1}):
        with pytest.raises(ValueError, match="ControllerConstants"):
            ControllerConstants.of(bad)


def test_exported_policy_json_is_strict(tmp_path):
    """export_policy writes strict JSON (a NaN in the metadata becomes null) that load_policy,
    which refuses NaN literals, reads back."""
    from types import SimpleNamespace

    from flax import traverse_util

    from jaxsat.training import checkpoints as ck
    from jaxsat.validation import refuse_json_constant

    src = ck.SHIPPED_POLICY_DIR
    meta = json.loads((src / "policy.json").read_text())
    with np.load(src / "params.npz") as z:
        w = {k: z[k] for k in z.files}
    norm = SimpleNamespace(mean=w["normalizer/mean"], std=w["normalizer/std"])
    flat = {k[len("policy/") :]: v for k, v in w.items() if k.startswith("policy/")}
    params = (norm, traverse_util.unflatten_dict(flat, sep="/"))
    extra = {"final_eval_metrics": {"eval/episode_reward": float("nan")}, "wall_s": np.float32(2)}
    out = ck.export_policy(tmp_path / "exp", params, meta["network"], extra)
    doc = json.loads((out / "policy.json").read_text(), parse_constant=refuse_json_constant)
    assert doc["final_eval_metrics"]["eval/episode_reward"] is None and doc["wall_s"] == 2.0
    pol = ck.load_policy(out)
    obs = np.full((4, 6), 0.1, np.float32)
    np.testing.assert_array_equal(np.asarray(pol(obs)), np.asarray(ck.load_policy(src)(obs)))


# --- 5. env and gym starts ----------------------------------------------------------------
def test_env_and_gym_refuse_bad_explicit_starts():
    import jax

    from jaxsat.envs import WaypointEnv
    from jaxsat.gym import WaypointGymEnv, WaypointVectorEnv

    env = WaypointEnv()
    with pytest.raises(ValueError, match="start must be finite"):
        env.reset_to(jnp.array([jnp.nan, 0.0, 0.0]), jnp.zeros(3), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"goal must lie within \|x\|, \|y\|, \|z\| <= 1500"):
        env.reset_to(jnp.zeros(3), jnp.array([1e9, 0.0, 0.0]), jax.random.PRNGKey(0))
    g = WaypointGymEnv()
    with pytest.raises(ValueError, match="start must lie within"):
        g.reset(options={"start": [1e9, 0, 0], "goal": [0, 0, 0]})
    with pytest.raises(ValueError, match="real numbers"):
        g.reset(options={"start": [True, 0, 0], "goal": [0, 0, 0]})
    obs, _ = g.reset(options={"start": [1500.0, -1500.0, 0], "goal": [-1500.0, 1500.0, 0]})
    assert g.observation_space.contains(obs)  # the extreme allowed start is inside the space
    v = WaypointVectorEnv(2)
    with pytest.raises(ValueError, match="start must be finite"):
        v.reset(options={"start": np.full((2, 3), np.nan), "goal": np.zeros((2, 3))})
