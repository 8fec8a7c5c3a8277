"""train.py --task (a registered task's env, its recipe, a zoo filter) and the task
evaluation.

One smoke training run of the docking task (subprocess, float32, 2 host devices, no final
evaluation); the argument checks call train.main in-process (they fail before any compile);
the evaluation is checked against a step-by-step loop on a hand-written feedback law; the
shipped docking_ppo docks 64 fresh episodes in one compiled program.
"""

from __future__ import annotations

import json
import os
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
from jaxsat.constants import DEFAULT_TASK  # noqa: E402
from jaxsat.envs import make  # noqa: E402
from jaxsat.envs.registry import TASK_NAMES  # noqa: E402
from jaxsat.policy import ControllerConstants, policy_digest  # noqa: E402
from jaxsat.rta import zoo  # noqa: E402
from jaxsat.training import checkpoints as ck  # noqa: E402
from jaxsat.training.config import (  # noqa: E402
    PRESETS,
    RTA_CHOICES,
    TASK_RECIPES,
    ZOO_RTA_CHOICES,
    PPOConfig,
    task_config_error,
)
from jaxsat.training.task_envs import with_zoo_rta  # noqa: E402
from jaxsat.training.task_eval import episode_stats, evaluate_task  # noqa: E402


@pytest.fixture(scope="module")
def docking_smoke(tmp_path_factory):
    run = tmp_path_factory.mktemp("task") / "smoke"
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    args = ["--task", "docking", "--preset", "smoke", "--out", str(run), "--final-episodes", "0"]
    p = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return run, p.stdout


def test_docking_smoke_run_exports_a_docking_policy(docking_smoke):
    run, out = docking_smoke
    assert "training PPO on DockingEnv" in out
    info = json.loads((run / "run.json").read_text())
    assert info["task"] == "docking" and info["env"]["mass"] == 12.0
    meta = json.loads((run / "policy" / "policy.json").read_text())
    assert meta["task"] == "docking"
    assert meta["network"]["observation_size"] == 8 and meta["network"]["action_size"] == 3
    assert meta["controller"] == {"f_c": 1.0, "mass": 12.0, "dt": 1.0, "obs_position_scale": 1.0}
    pol = ck.load_policy(run / "policy")
    # the export and the run's newest checkpoint are one policy (the task is in both digests)
    assert pol.digest == ck.load_policy(run).digest == info["policy"]["digest"]
    a = np.asarray(pol(jnp.zeros((5, 8), jnp.float32)))
    assert a.shape == (5, 3) and np.all(np.abs(a) <= 1.0)


def test_policy_digest_covers_the_task():
    arrays = {"w": np.arange(6, dtype=np.float32)}
    net, c = {"observation_size": 8}, ControllerConstants()
    waypoint = policy_digest(arrays, net, c)
    assert policy_digest(arrays, net, c, DEFAULT_TASK) == waypoint  # as before tasks existed
    assert policy_digest(arrays, net, c, "docking") != waypoint
    assert policy_digest(arrays, net, c, "docking") != policy_digest(arrays, net, c, "other")


def test_recipes_name_registered_tasks_presets_and_zoo_filters():
    assert set(TASK_RECIPES) <= set(TASK_NAMES) and DEFAULT_TASK in TASK_RECIPES
    assert all(r.preset in PRESETS for r in TASK_RECIPES.values())
    assert set(ZOO_RTA_CHOICES) <= set(zoo.names())
    assert not set(ZOO_RTA_CHOICES) & set(RTA_CHOICES)
    for task, recipe in TASK_RECIPES.items():
        env = make(task, **recipe.train_env)  # the recipe's training env is a valid one
        if task != DEFAULT_TASK:
            assert recipe.success in env.metric_names
    assert task_config_error("docking", PPOConfig(rta="default")) is not None
    assert task_config_error("waypoint", PPOConfig(rta=ZOO_RTA_CHOICES[0])) is not None
    assert task_config_error("docking", PPOConfig(train_vel_noise=0.5)) is not None
    assert task_config_error("docking", PPOConfig(rta=ZOO_RTA_CHOICES[2])) is None


@pytest.mark.parametrize(
    "args, message",
    [
        (["--task", "nope"], "argument --task: invalid choice: 'nope'"),
        (["--rta", "nope"], "docking3d-explicit-optimization"),
        (["--task", "docking", "--rta", "default"], "task 'docking' takes off or a zoo filter"),
        (["--rta", "docking3d-explicit-optimization"], "task 'waypoint' takes off, pure"),
        (["--task", "docking", "--eta", "2"], "--eta is a waypoint-task parameter"),
        (["--task", "docking", "--randomize"], "PPOConfig.randomize = True is a waypoint"),
    ],
)
def test_bad_task_and_rta_are_one_line_errors(args, message, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        train_cli.main([*args, "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    assert len([ln for ln in err.splitlines() if "error" in ln]) == 1
    assert not out.exists()


def test_zoo_filter_in_the_task_loop_applies_the_filters_own_action():
    """The filtered env's plant executes zoo.make(name)'s action (checked by calling the
    filter directly), and the policy's proposed action where the filter is inactive."""
    name = "docking3d-explicit-optimization"
    env = make("docking")
    safe = with_zoo_rta(env, name)
    filt = zoo.make(name, m=12.0, n=0.001027)
    fast_in = jnp.array([10.0, 0.0, 0.0, -1.0, 0.0, 0.0])  # 1 m/s toward the chief at 10 m
    slow = jnp.array([100.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    u_des = jnp.array([-1.0, 0.0, 0.0])
    step = jax.jit(lambda e_state, a, e=safe: e.step(e_state, a))
    for start, active in ((fast_in, True), (slow, False)):
        st = safe.reset_to(start, jax.random.PRNGKey(0))
        new = step(st, u_des)
        u_ref, info = filt(start[None].astype(jnp.float64), u_des[None] * 1.0, 1.0)
        assert bool(info.active[0]) is active
        applied = new.pipeline_state.held  # the thrust the plant held over the step, N
        np.testing.assert_allclose(np.asarray(applied)[0], np.asarray(u_ref)[0], atol=1e-5)
        # the unfiltered env applies the proposed action
        raw = env.step(env.reset_to(start, jax.random.PRNGKey(0)), u_des)
        np.testing.assert_allclose(np.asarray(raw.pipeline_state.held)[0], u_des, atol=1e-6)


def _pd(obs):
    """A speed-scheduled feedback law (docs/tasks.md): toward the chief at
    min(0.5 v_lim, 0.05 d), thrust 12 (v_des - v) N clipped to 1 N."""
    r, v, vlim = obs[..., :3], obs[..., 3:6], obs[..., 7:8]
    d = jnp.linalg.norm(r, axis=-1, keepdims=True)
    v_des = -r / jnp.maximum(d, 1e-6) * jnp.minimum(0.5 * vlim, 0.05 * d)
    return jnp.clip(12.0 * (v_des - v), -1.0, 1.0)


def test_task_evaluation_counts_match_a_step_by_step_loop():
    """evaluate_task's per-episode counts against a plain Python loop over env.step."""
    env = make("docking")
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    got = episode_stats(_pd, env, keys)
    step = jax.jit(env.step)
    for i, key in enumerate(keys):
        state, n, over, success = env.reset(key), 0, 0, 0
        while n < env.params.max_steps:
            state = step(state, _pd(state.obs))
            n += 1
            over += int(state.info["velocity_constraint"] != 0)
            success += int(state.metrics["success"] > 0)
            if state.done > 0:
                break
        assert got["length"][i] == n and got["term/velocity_constraint"][i] == over
        assert got["metric/success"][i] == success == 1  # the feedback law docks
    summary = evaluate_task(_pd, env, 2, 7)
    assert summary["success_rate"] == 1.0 and summary["steps"] == int(got["length"].sum())


def test_shipped_docking_ppo_docks_fresh_episodes():
    """The shipped docking_ppo on 64 fresh episodes (float32, one program): >= 95% dock (the
    1,000-episode figure is in docs/tasks.md)."""
    pol = ck.load_policy("docking_ppo")
    assert pol.meta["task"] == "docking" and pol.controller.mass == 12.0
    out = evaluate_task(pol, make("docking"), 64, 2024, TASK_RECIPES["docking"].success)
    assert out["episodes"] == 64
    assert out["success_rate"] >= 0.95, out
