"""train.py, checkpoints, export and load_policy (issue 3).

One smoke training run (subprocess, float32, 2 host devices) is shared by the module; the
argument-validation tests call train.main in-process (they fail before anything compiles)
plus one subprocess check of the exit status.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train as train_cli  # noqa: E402
from jaxsat.envs import WaypointParams  # noqa: E402
from jaxsat.training import checkpoints as ck  # noqa: E402
from jaxsat.training.ppo import PRESETS, RunError, validate_run_dir  # noqa: E402


def _run_train(args, timeout=240, cwd=ROOT, extra_env=None):
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    env.update(extra_env or {})
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("train") / "smoke"
    p = _run_train(
        ["--preset", "smoke", "--out", str(run), "--final-episodes", "0"],
        extra_env={"JAX_LOG_COMPILES": "1"},  # for test_one_evaluation_program
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return run, p.stdout, p.stderr


def test_one_evaluation_program(smoke_run):
    """brax's evaluator is lowered once over the run's three evals (jaxsat._compat), and no
    program is built for the eval env's reset alone (brax compiled one only for a buffer)."""
    err = smoke_run[2]
    lowered = [ln for ln in err.splitlines() if "jaxpr to MLIR module conversion" in ln]
    assert sum("jit(generate_eval_unroll)" in ln for ln in lowered) == 1, lowered
    assert not any("jit(reset)" in ln for ln in lowered), lowered


def test_smoke_training_end_to_end(smoke_run):
    run, out, _ = smoke_run
    cfg = PRESETS["smoke"]
    assert out.splitlines()[0].startswith("note: the smoke preset is a pipeline check")
    assert out.rstrip().endswith("train with the default preset (python train.py) for one")
    # progress lines: steps, steps/s, success, return, elapsed, ETA
    lines = [ln for ln in out.splitlines() if ln.startswith("step ")]
    assert len(lines) == cfg.num_evals
    for key in ("steps/s", "success", "return", "elapsed", "ETA"):
        assert key in lines[-1]
    recs = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [i * cfg.eval_interval for i in range(cfg.num_evals)]
    assert all(0.0 <= r["eval_success"] <= 1.0 for r in recs)
    assert all(np.isfinite(r["eval_return"]) for r in recs)
    cks = ck.list_checkpoints(run / "checkpoints")
    assert [s for s, _ in cks] == [i * cfg.eval_interval for i in range(1, cfg.num_evals)]
    # training really ran: the observation normalizer has seen exactly one observation per
    # environment step (summed over both devices), and every PPO update moved the policy
    prev = None
    for step, path in cks:
        norm, policy, value = ck.load_checkpoint(path)
        assert int(norm.count) == step
        leaves = [np.asarray(x) for x in jax.tree.leaves((policy, value))]
        assert all(np.all(np.isfinite(x)) for x in leaves)
        if prev is not None:
            assert any(not np.array_equal(a, b) for a, b in zip(leaves, prev))
        prev = leaves
    meta = json.loads((run / "policy" / "policy.json").read_text())
    assert meta["steps"] == cfg.total_steps and meta["preset"] == "smoke"
    assert "train.py" in meta["command"] and meta["wall_s"] > 0
    assert meta["env"]["speed_cap"] == WaypointParams().speed_cap
    size = sum(f.stat().st_size for f in (run / "policy").iterdir())
    assert size < 2_000_000


def test_export_load_identical_actions(smoke_run):
    run, _, _ = smoke_run
    params = ck.load_checkpoint(run)  # latest checkpoint = the final params
    netcfg = ck.checkpoint_network_config(run)
    from_ckpt = ck.policy_from_params(params, netcfg)
    exported = ck.load_policy(run / "policy")
    obs = jax.random.normal(jax.random.PRNGKey(1), (257, 6), jnp.float32)
    obs = obs * jnp.array([0.3, 0.3, 0.3, 2.0, 2.0, 2.0], jnp.float32)
    a_ckpt = np.asarray(jax.jit(from_ckpt)(obs))
    a_exp = np.asarray(jax.jit(exported)(obs))
    assert a_exp.dtype == np.float32 and a_exp.shape == (257, 3)
    np.testing.assert_array_equal(a_exp, a_ckpt)
    assert np.all(np.abs(a_exp) <= 1.0)
    # batched over any leading shape, float64 input under x64 (eager vs jit may differ in
    # float32 rounding from a different fusion order: ~1e-7 per layer)
    a3 = np.asarray(exported(np.asarray(obs, np.float64).reshape(257, 1, 6)))
    np.testing.assert_allclose(a3.reshape(257, 3), a_exp, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(exported(obs[0])), a_exp[0], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(jax.jit(exported)(obs)), a_exp)  # deterministic
    # independent reference: the exported MLP evaluated in numpy float64
    with np.load(run / "policy" / "params.npz") as z:
        w = {k: z[k].astype(np.float64) for k in z.files}
    x = (np.asarray(obs, np.float64) - w["normalizer/mean"]) / w["normalizer/std"]
    layers = sorted(
        {k.split("/")[2] for k in w if k.startswith("policy/params/")},
        key=lambda s: int(s.split("_")[1]),
    )
    for i, name in enumerate(layers):
        x = x @ w[f"policy/params/{name}/kernel"] + w[f"policy/params/{name}/bias"]
        if i < len(layers) - 1:
            x = x / (1.0 + np.exp(-x))  # swish
    ref = np.tanh(x[:, :3])  # tanh-normal mode: tanh of the location
    np.testing.assert_allclose(a_exp, ref, atol=2e-5)


def test_resume_continues_step_count(smoke_run, tmp_path):
    run, _, _ = smoke_run
    cfg = PRESETS["smoke"]
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    shutil.rmtree(copy / "policy")
    # simulate a kill after the first checkpoint: drop the last one and its metrics line
    last = ck.latest_checkpoint(copy / "checkpoints")[1]
    shutil.rmtree(last)
    lines = (copy / "metrics.jsonl").read_text().splitlines()
    (copy / "metrics.jsonl").write_text("\n".join(lines[:-1]) + "\n")
    (copy / "checkpoints" / f"{cfg.total_steps:012d}").mkdir()  # a half-written one
    # a relative run directory, as the interrupted run prints it (orbax wants absolute paths)
    p = _run_train(["--resume", "resumed", "--final-episodes", "0"], cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert not (tmp_path / "resumed.lock").exists()  # a clean exit leaves no lock file
    assert f"step {cfg.eval_interval:,}" in p.stdout  # resumed from that checkpoint
    recs = [json.loads(ln) for ln in (copy / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [i * cfg.eval_interval for i in range(cfg.num_evals)]
    steps = [s for s, _ in ck.list_checkpoints(copy / "checkpoints")]
    assert steps[-1] == cfg.total_steps
    meta = json.loads((copy / "policy" / "policy.json").read_text())
    assert meta["steps"] == cfg.total_steps
    assert meta["preset"] == "smoke"  # the run's own preset, not the flag's default
    assert json.loads((copy / "run.json").read_text())["segments"] == 2


def test_one_digest_for_a_run_its_checkpoints_and_its_export(smoke_run):
    """A run directory (its newest complete checkpoint), its checkpoints directory, that
    step directory and the export are one policy: one digest, recorded in run.json."""
    run, _, _ = smoke_run
    digest = ck.load_policy(run / "policy").digest
    newest = ck.latest_checkpoint(run / "checkpoints")[1]
    for name in (run, run / "checkpoints", newest):
        assert ck.load_policy(name).digest == digest, name
    assert json.loads((run / "run.json").read_text())["policy"]["digest"] == digest
    older = ck.list_checkpoints(run / "checkpoints")[0][1]
    assert ck.load_policy(older).digest != digest


def test_a_run_with_a_damaged_newest_checkpoint_as_policy_falls_back(smoke_run, tmp_path):
    run, _, _ = smoke_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy, ignore=lambda d, names: ["policy"] if Path(d) == run else [])
    cks = ck.list_checkpoints(copy / "checkpoints")
    for f in cks[-1][1].rglob("*"):
        if f.is_file() and f.name not in (ck.COMPLETE_FILE, ck.NETWORK_FILE):
            f.write_bytes(b"\x00garbage")
    logs = []
    p = ck.load_policy(copy, log=logs.append)
    assert p.digest == ck.load_policy(cks[-2][1]).digest and p.meta["step"] == cks[-2][0]
    assert len(logs) == 2 and "is damaged" in logs[0] and "using checkpoint" in logs[1]
    assert str(cks[-1][1]) in logs[0] and str(cks[-2][1]) in logs[1]
    assert all("\n" not in m for m in logs)
    with pytest.raises(ck.CheckpointError, match="corrupt") as e:
        ck.load_policy(cks[-1][1])  # the damaged one named itself: refused, in one line
    assert "\n" not in str(e.value) and len(str(e.value)) < 400


def test_resume_falls_back_past_a_damaged_checkpoint_and_locks_the_run(smoke_run, tmp_path):
    from jaxsat.locks import LockedError
    from jaxsat.training.rundir import open_run

    run, _, _ = smoke_run
    copy = tmp_path / "damaged"
    shutil.copytree(run, copy)
    cks = ck.list_checkpoints(copy / "checkpoints")
    assert len(cks) >= 2

    def damage(step_dir):
        for f in step_dir.rglob("*"):
            if f.is_file() and f.name not in (ck.COMPLETE_FILE, ck.NETWORK_FILE):
                f.write_bytes(b"\x00garbage")

    damage(cks[-1][1])
    logs = []
    r = open_run(PRESETS["smoke"], copy, resume=True, log=logs.append)
    try:
        assert r.restore == cks[-2][1] and r.start_step == cks[-2][0]
        assert any("damaged" in m for m in logs) and any("falling back" in m for m in logs)
        with pytest.raises(LockedError, match=f"pid {os.getpid()}"):
            open_run(PRESETS["smoke"], copy, resume=True, log=logs.append)  # a second trainer
    finally:
        r.lock.release()
    for _, p in cks:
        damage(p)
    p = _run_train(["--resume", str(copy), "--final-episodes", "0"])
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-3000:]
    assert "no complete checkpoint loads" in lines[-1] and str(cks[-1][1]) in lines[-1]


def test_missing_and_corrupt_checkpoints(smoke_run, tmp_path):
    run, _, _ = smoke_run
    with pytest.raises(ck.CheckpointError, match="does not exist"):
        ck.load_checkpoint(tmp_path / "nowhere")
    with pytest.raises(ck.CheckpointError, match="no complete checkpoint"):
        ck.load_checkpoint(tmp_path)
    bad = tmp_path / "ckpts"
    shutil.copytree(run / "checkpoints", bad)
    step_dir = ck.latest_checkpoint(bad)[1]
    for f in step_dir.rglob("*"):
        if f.is_file() and f.name not in (ck.COMPLETE_FILE, ck.NETWORK_FILE):
            f.write_bytes(b"\x00garbage")
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.load_checkpoint(step_dir)
    incomplete = tmp_path / "ckpts2" / f"{123:012d}"
    shutil.copytree(step_dir, incomplete)
    (incomplete / ck.COMPLETE_FILE).unlink()
    with pytest.raises(ck.CheckpointError, match="incomplete"):
        ck.load_checkpoint(incomplete)
    exp = tmp_path / "policy"
    shutil.copytree(run / "policy", exp)
    (exp / "params.npz").write_bytes(b"not a zip")
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.load_policy(exp)
    with pytest.raises(ck.CheckpointError, match="does not exist"):
        ck.load_policy(tmp_path / "no_policy")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--timesteps", "-5"], "--timesteps must be a positive integer"),
        (["--num-envs", "33"], "not divisible by the 2 devices"),
        (["--preset", "nope"], "invalid choice: 'nope'"),
        (["--eta", "-1"], "WaypointParams.eta"),
        (["--speed-cap", "0"], "WaypointParams.speed_cap"),
        (["--activation", "sigmoid"], "invalid choice: 'sigmoid'"),
        (["--obs-norm", "maybe"], "invalid choice: 'maybe'"),
        (["--train-vel-noise", "-1"], "PPOConfig.train_vel_noise"),
    ],
)
def test_bad_arguments_in_process(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        train_cli.main([*args, "--out", str(out)])
    assert e.value.code != 0
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_network_options_validated():
    with pytest.raises(ValueError, match=r"PPOConfig.activation must be one of \['elu'"):
        dataclasses.replace(PRESETS["paper"], activation="sigmoid")
    assert PRESETS["paper"].activation == "swish"  # brax's default; the shipped policy's


def test_non_default_network_trains_exports_and_loads(tmp_path):
    """--activation relu --obs-norm off reach the exported policy and load back."""
    out = tmp_path / "relu"
    p = _run_train(
        ["--preset", "smoke", "--out", str(out), "--final-episodes", "0"]
        + ["--activation", "relu", "--obs-norm", "off"]
    )
    assert p.returncode == 0, p.stderr[-3000:]
    net = json.loads((out / "policy" / "policy.json").read_text())["network"]
    assert net["activation"] == "relu" and net["normalize_observations"] is False
    policy = ck.load_policy(out / "policy")
    obs = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    act = np.asarray(policy(obs))
    assert act.shape == (5, 3) and np.all(np.abs(act) <= 1.0)
    # the loaded network applies ReLU: recompute the mean head by hand from the weights
    with np.load(out / "policy" / "params.npz") as z:
        w = {k: z[k] for k in z.files}
    h = obs
    for i in range(3):
        h = h @ w[f"policy/params/hidden_{i}/kernel"] + w[f"policy/params/hidden_{i}/bias"]
        if i < 2:
            h = np.maximum(h, 0.0)
    np.testing.assert_allclose(act, np.tanh(h[:, :3]), atol=1e-5)


def test_resume_refuses_network_change(smoke_run, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    run, _, _ = smoke_run
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--resume", str(run), "--activation", "tanh"])
    assert e.value.code == 2
    assert "cannot change a resumed run" in capsys.readouterr().err


def test_output_dir_holding_another_run(smoke_run, tmp_path, capsys):
    run, _, _ = smoke_run
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*")}
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--preset", "smoke", "--out", str(run)])
    assert e.value.code != 0
    assert "already holds another training run" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*")} == before
    with pytest.raises(RunError, match="no run.json"):
        validate_run_dir(tmp_path, resume=True)


def test_env_params_strict_json_round_trip():
    for cap in (8.0, float("inf")):
        p = WaypointParams(speed_cap=cap, start_scale=(1.0, 2.0, 3.0))
        text = json.dumps(ck.env_params_to_json(p), allow_nan=False)  # strict JSON
        assert WaypointParams(**ck.env_params_from_json(json.loads(text))) == p


def test_bad_input_subprocess_exit_status(tmp_path):
    out = tmp_path / "run"
    p = _run_train(["--preset", "smoke", "--timesteps", "-1", "--out", str(out)], timeout=120)
    assert p.returncode == 2
    assert "--timesteps must be a positive integer" in p.stderr
    assert not out.exists()


def test_shipped_policy_loads_and_is_jittable():
    if not (ck.SHIPPED_POLICY_DIR / "policy.json").is_file():
        pytest.skip("no shipped policy in this checkout")
    import jaxsat

    pol = jaxsat.load_policy()
    obs = jnp.zeros((4, 6), jnp.float64)
    a = jax.jit(pol)(obs)
    assert a.shape == (4, 3) and a.dtype == jnp.float32
    # far from the goal along +x the policy must thrust towards it (-x)
    far = jnp.array([[0.4, 0.0, 0.0, 0.0, 0.0, 0.0]])
    assert float(pol(far)[0, 0]) < -0.5


# --- controller constants recorded with a policy (issue 12) ----------------------------------

TRAINED_DEFAULTS = {"f_c": 1.0, "mass": 1.0, "dt": 1.0, "obs_position_scale": 1000.0}


def test_export_records_controller_constants(smoke_run, tmp_path):
    run, _, _ = smoke_run
    # train.py's export: the WaypointParams trained with
    meta = json.loads((run / "policy" / "policy.json").read_text())
    assert meta["controller"] == TRAINED_DEFAULTS
    # export_policy with other constants writes those, and load_policy exposes them
    params, netcfg = ck.load_checkpoint(run), ck.checkpoint_network_config(run)
    p = WaypointParams(f_c=2.0, mass=0.5, obs_position_scale=500.0)
    ck.export_policy(tmp_path / "p", params, netcfg, {"note": "test"}, controller=p)
    doc = json.loads((tmp_path / "p" / "policy.json").read_text())
    want = {"f_c": 2.0, "mass": 0.5, "dt": 1.0, "obs_position_scale": 500.0}
    assert doc["controller"] == want and doc["note"] == "test"
    loaded = ck.load_policy(tmp_path / "p")
    assert loaded.controller == ck.ControllerConstants(**want)
    assert loaded.meta["note"] == "test"
    # a run directory's policy takes them from its run.json
    assert ck.load_policy(run).controller == ck.ControllerConstants(**TRAINED_DEFAULTS)


def test_loaded_policy_exposes_constants_and_stays_a_static_jit_argument():
    if not (ck.SHIPPED_POLICY_DIR / "policy.json").is_file():
        pytest.skip("no shipped policy in this checkout")
    import jaxsat

    pol = jaxsat.load_policy()
    assert isinstance(pol, ck.LoadedPolicy)
    assert dataclasses.asdict(pol.controller) == TRAINED_DEFAULTS
    assert pol.meta["controller"] == TRAINED_DEFAULTS and pol.network_config["action_size"] == 3
    run = jax.jit(lambda p, obs: p(obs), static_argnums=0)
    obs = jnp.zeros((2, 6), jnp.float32)
    np.testing.assert_array_equal(np.asarray(run(pol, obs)), np.asarray(pol(obs)))
    assert hash(pol) == hash(pol) and pol == pol


def test_policy_json_without_constants_gets_defaults(tmp_path):
    if not (ck.SHIPPED_POLICY_DIR / "policy.json").is_file():
        pytest.skip("no shipped policy in this checkout")
    old = tmp_path / "old"
    shutil.copytree(ck.SHIPPED_POLICY_DIR, old)
    doc = json.loads((old / "policy.json").read_text())
    doc.pop("controller")
    doc["env"]["f_c"] = 2.0  # an export before the controller block: its env block counts
    (old / "policy.json").write_text(json.dumps(doc))
    assert ck.load_policy(old).controller == ck.ControllerConstants(f_c=2.0)
    doc.pop("env")  # nothing recorded: today's defaults
    (old / "policy.json").write_text(json.dumps(doc))
    assert dataclasses.asdict(ck.load_policy(old).controller) == TRAINED_DEFAULTS


def test_constant_mismatch_raises_naming_the_constant():
    pol = ck.LoadedPolicy(lambda obs: obs[..., :3], ck.ControllerConstants(f_c=2.0))
    same = dict(f_c=2.0 * (1 + 1e-12), mass=1.0, dt=1.0, obs_position_scale=1000.0)
    ck.check_policy_constants(pol, **same)  # within the 1e-9 relative tolerance
    for name, value in (("f_c", 1.0), ("mass", 2.0), ("dt", 0.5), ("obs_position_scale", 1.0)):
        kw = {**same, name: value}
        with pytest.raises(
            ValueError, match=rf"^policy constant {name}: .*trained with {name} = "
        ) as e:
            ck.check_policy_constants(pol, **kw)
        assert "\n" not in str(e.value) and repr(float(value)) in str(e.value)
    ck.check_policy_constants(lambda obs: obs, **{**same, "f_c": 9.0})  # a plain callable: none


def test_training_process_flags_keep_what_the_user_set():
    """configure_process: the device count and LLVM's fast-compile flag are added to XLA_FLAGS
    only where the user has not set them."""
    from jaxsat.cli.training_process import configure_process

    env = {}
    configure_process(env)
    flags = env["XLA_FLAGS"].split()
    assert "--xla_llvm_disable_expensive_passes=true" in flags
    assert any(f.startswith("--xla_force_host_platform_device_count=") for f in flags)
    env = {"XLA_FLAGS": "--xla_llvm_disable_expensive_passes=false"}
    configure_process(env)
    assert "--xla_llvm_disable_expensive_passes=true" not in env["XLA_FLAGS"].split()
