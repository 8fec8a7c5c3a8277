"""Docking env: the CW step against scipy's expm, the reward terms and end conditions against
the peer's formulas written out in numpy (safe-autonomy-sims 4.2.3, docs/tasks.md), starts,
seeded resets, validation and the task registry."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxsat.envs import DockingEnv, DockingParams, make
from jaxsat.envs.docking import STATUS_NAMES

N, M = 0.001027, 12.0


def _cw_zoh(n=N, dt=1.0, m=M):
    """Independent CW ZOH matrices (Phi (6,6), Gamma (6,3) per N) from the augmented expm."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
    Maug = np.zeros((9, 9))
    Maug[:6, :6], Maug[3:6, 6:] = A * dt, np.eye(3) * dt / m
    E = scipy.linalg.expm(Maug)
    return E[:6, :6], E[:6, 6:]


def _peer_step(x, u, t, viol, peer=True, max_time=2000.0):
    """The peer's step in numpy (gym/docking/docking_v0.py:218-366, reward.py, utils.py) from
    state x (6,) at time t - 1 under action u -> (state, reward, terms, flags, violation)."""
    Phi, Gam = _cw_zoh()
    u = np.clip(u, -1, 1)
    xn = Phi @ x + Gam @ u
    d0, d = np.linalg.norm(x[:3]), np.linalg.norm(xn[:3])
    v0, v = np.linalg.norm(x[3:]), np.linalg.norm(xn[3:])
    vlim = 0.2 + 2.0 * N * (d - 0.5)
    a = math.log(2.0) / 100.0
    dv = abs(v - v0) if peer else np.abs(u).sum() / M
    w = 1 / M if peer else 0.01
    docked, crash = d < 0.2 and v < vlim, d < 0.2 and not v < vlim
    viol = viol + max(v - vlim, 0.0)
    timeout = t > max_time if peer else (t >= max_time and not (d < 0.2 or d > 1e4 or viol > 5))
    terms = {
        "distance_pivot": 2.0 * (math.exp(-a * d) - math.exp(-a * d0)),
        "delta_v": -w * dv,
        "velocity_constraint": min(-(v - vlim), 0.0),
        "success": (1 + (1 - t / max_time)) if docked else 0.0,
        "timeout": -1.0 if timeout else 0.0,
        "crash": -1.0 if crash else 0.0,
        "out_of_bounds": -1.0 if d > 1e4 else 0.0,
    }
    flags = dict(docked=docked, crash=crash, oob=d > 1e4, over=viol > 5, timeout=timeout)
    return xn, sum(terms.values()), terms, flags, viol


@pytest.fixture(scope="module")
def envs():
    """(env, jit reset_to, jit step) per mode, float64."""
    out = {}
    for mode in ("peer", "fixed"):
        env = DockingEnv(DockingParams(peer_compatible=mode == "peer", dtype="float64"))
        out[mode] = (env, jax.jit(env.reset_to), jax.jit(env.step), jax.jit(jax.vmap(env.reset)))
    return out


@pytest.mark.parametrize("mode", ["peer", "fixed"])
def test_step_matches_cw_expm_and_peer_reward(envs, mode):
    env, reset_to, step, _ = envs[mode]
    rng = np.random.default_rng(3)
    x = np.array([80.0, -60.0, 45.0, 0.05, -0.1, 0.02])
    s = reset_to(jnp.asarray(x), jax.random.PRNGKey(0))
    np.testing.assert_allclose(s.obs[:6], x)
    assert s.obs[6] == pytest.approx(np.linalg.norm(x[3:]))
    assert s.obs[7] == pytest.approx(0.2 + 2 * N * (np.linalg.norm(x[:3]) - 0.5))
    viol = 0.0
    for k in range(5):
        u = rng.uniform(-1.3, 1.3, 3)  # clipping included
        s = step(s, jnp.asarray(u))
        x, r, terms, _, viol = _peer_step(x, u, k + 1.0, viol, peer=mode == "peer")
        np.testing.assert_allclose(s.obs[:6], x, rtol=1e-12, atol=1e-12)
        assert float(s.reward) == pytest.approx(r, abs=1e-12)
        for name, val in terms.items():
            assert float(s.info[name]) == pytest.approx(val, abs=1e-12), name
        assert float(s.done) == 0 and STATUS_NAMES[int(s.info["status"])] == "Running"


# (start, expected peer status, terminated, truncated) on constructed states
CASES = {
    "docked": ([0.3, 0.0, 0.0, -0.15, 0.0, 0.0], "Success", True, False),
    "crash": ([0.5, 0.0, 0.0, -0.4, 0.0, 0.0], "Crash", True, False),
    "out_of_bounds": ([9999.5, 0.0, 0.0, 1.0, 0.0, 0.0], "Out of Bounds", False, True),
    "violation": ([100.0, 0.0, 0.0, 0.0, 6.0, 0.0], "Max Velocity Violation", False, True),
    # crash and violation at once: the peer's truncation status overwrites the crash
    "crash_and_violation": ([6.1, 0.0, 0.0, -6.0, 0.0, 0.0], "Max Velocity Violation", True, True),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("mode", ["peer", "fixed"])
def test_end_conditions(envs, mode, case):
    env, reset_to, step, _ = envs[mode]
    start, status, term, trunc = CASES[case]
    s = step(reset_to(jnp.asarray(start), jax.random.PRNGKey(0)), jnp.zeros(3))
    _, r, terms, flags, _ = _peer_step(np.asarray(start), np.zeros(3), 1.0, 0.0, mode == "peer")
    assert STATUS_NAMES[int(s.info["status"])] == status
    if mode == "fixed":  # every failure terminates; only the time limit truncates
        term, trunc = True, False
    assert bool(s.info["terminated"]) == term and bool(s.info["truncated"]) == trunc
    assert float(s.done) == 1.0
    assert float(s.reward) == pytest.approx(r, abs=1e-12)
    assert float(s.metrics["success"]) == flags["docked"]
    if case == "docked":
        assert float(s.info["success"]) == pytest.approx(2.0 - 1.0 / 2000.0)


@pytest.mark.parametrize("mode", ["peer", "fixed"])
def test_time_limit(mode):
    """The peer truncates at t > max_time (one step more); the default at t >= max_time."""
    p = DockingParams(peer_compatible=mode == "peer", max_time=3.0, dtype="float64")
    env = DockingEnv(p)
    step = jax.jit(env.step)
    s = env.reset_to(jnp.array([120.0, 0, 0, 0, 0, 0]), jax.random.PRNGKey(0))
    ends = []
    for _ in range(5):
        s = step(s, jnp.zeros(3))
        ends.append(float(s.done))
    k = ends.index(1.0) + 1
    assert k == p.max_steps == (4 if mode == "peer" else 3)
    assert STATUS_NAMES[int(s.info["status"])] == "Timeout"
    assert bool(s.info["truncated"]) and not bool(s.info["terminated"])
    assert float(s.info["time_limit"]) == 1.0 and float(s.info["timeout"]) == -1.0


@pytest.mark.parametrize("mode", ["peer", "fixed"])
def test_starts_and_seeded_resets(envs, mode):
    env, _, _, vreset = envs[mode]
    keys = jax.random.split(jax.random.PRNGKey(7), 2000)
    s = vreset(keys)
    np.testing.assert_array_equal(np.asarray(vreset(keys).obs), np.asarray(s.obs))  # bitwise
    assert not np.array_equal(np.asarray(vreset(keys + 1).obs), np.asarray(s.obs))
    obs = np.asarray(s.obs)
    r, v = np.linalg.norm(obs[:, :3], axis=1), np.linalg.norm(obs[:, 3:6], axis=1)
    assert r.min() >= 100.0 - 1e-9 and r.max() <= 150.0 + 1e-9
    assert v.min() >= 0.0 and v.max() <= 0.8 + 1e-12
    np.testing.assert_allclose(obs[:, 6], v)
    cz, cvz = obs[:, 2] / r, obs[:, 5] / np.maximum(v, 1e-12)
    if mode == "peer":  # the peer's quirk: z >= 0 and vz >= 0 only
        assert cz.min() >= 0.0 and cvz.min() >= 0.0
    else:  # isotropic: cos(polar) ~ U(-1, 1): mean 0, variance 1/3 (2000 draws: 5 sigma)
        for c in (cz, cvz):
            assert abs(c.mean()) < 5 * math.sqrt(1 / 3 / 2000)
            assert abs(c.var() - 1 / 3) < 5 * math.sqrt(4 / 45 / 2000)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="docking_radius"):
        DockingParams(docking_radius=-1.0)
    with pytest.raises(ValueError, match="start_radius"):
        DockingParams(start_radius=(100.0, 20000.0))
    with pytest.raises(ValueError, match="pivot_ratio"):
        DockingParams(pivot_ratio=1.0)
    with pytest.raises(ValueError, match="peer_compatible"):
        DockingParams(peer_compatible="yes")
    env = DockingEnv()
    with pytest.raises(ValueError, match="deputy"):
        env.reset_to(np.zeros(5), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="max_distance"):
        env.reset_to(np.array([2e4, 0, 0, 0, 0, 0.0]), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="reset option"):
        env.start_from_options({"deputy": [1.0, 2.0, np.nan, 0, 0, 0]})


def test_registry():
    assert isinstance(make("docking"), DockingEnv)
    assert make("docking", peer_compatible=True).params.max_steps == 2001
    assert make("waypoint", success_radius=15.0).params.success_radius == 15.0
    with pytest.raises(ValueError, match="unknown task 'nope'; tasks: waypoint, docking"):
        make("nope")
    with pytest.raises(ValueError, match="no parameter bogus; parameters: n, mass"):
        make("docking", bogus=1)


# --- gymnasium ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gym_docking():
    import gymnasium

    from jaxsat.gym import register_envs

    assert "jaxsat/Docking-v0" in register_envs()
    return gymnasium.make("jaxsat/Docking-v0", render_mode="rgb_array")


def test_gym_docking_passes_env_checker(gym_docking):
    from gymnasium.utils.env_checker import check_env

    assert gym_docking.spec.id == "jaxsat/Docking-v0"
    check_env(gym_docking.unwrapped)  # render check included (rgb_array)
    gym_docking.reset(seed=0)
    img = gym_docking.render()
    assert img.shape == (160, 320, 3) and img.dtype == np.uint8


def test_gym_docking_reset_options_and_seeds(gym_docking):
    env = gym_docking.unwrapped
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    x = np.array([0.3, 0.0, 0.0, -0.15, 0.0, 0.0])
    obs, info = env.reset(seed=0, options={"deputy": x})
    np.testing.assert_allclose(obs[:6], x, rtol=1e-6)
    assert info["status"] == "Running"
    obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
    assert term and not trunc and info["status"] == "Success"
    assert r == pytest.approx(_peer_step(x, np.zeros(3), 1.0, 0.0, peer=False)[1], abs=1e-5)
    with pytest.raises(ValueError, match="reset options must be"):
        env.reset(options={"start": [0.0] * 6})


def test_gym_id_in_a_fresh_process():
    """A fresh process makes the env from its id alone (gymnasium imports jaxsat.gym_ids)."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import gymnasium\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gymnasium.make('jaxsat.gym_ids:jaxsat/Docking-v0', render_mode='rgb_array')\n"
        "check_env(env.unwrapped)\n"
        "print(env.spec.id, env.observation_space.shape)\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().splitlines()[-1] == "jaxsat/Docking-v0 (8,)"


def test_runs_under_brax_training_wrappers():
    """brax's Vmap and Episode wrappers (PPO's): a metric added outside (brax's acting adds
    "reward") survives the step; the time limit is flagged for truncation."""
    from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

    env = EpisodeWrapper(VmapWrapper(DockingEnv(DockingParams(max_time=3.0))), 10, 1)
    s = env.reset(jax.random.split(jax.random.PRNGKey(0), 4))
    s = s.replace(metrics={**s.metrics, "reward": jnp.zeros(4)})
    step = jax.jit(env.step)
    for _ in range(3):
        s = step(s, jnp.zeros((4, 3)))
    assert s.done.tolist() == [1.0] * 4
    assert "reward" in s.metrics and s.info["time_limit"].tolist() == [1.0] * 4


def test_cw_increment_form_keeps_float32_drift_small():
    """CWPlant(increment=True) (the docking envs' plant): the same step as Phi rel + Gamma u,
    whose float32 rounding stays ~1e-4 m over 200 steps at 150 m (the matrix form's, ~1e-3)."""
    from jaxsat.plants.cw import CWPlant

    Phi, Gam = _cw_zoh()
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-150, 150, (64, 3)), rng.uniform(-0.08, 0.08, (64, 3))], 1)
    us = rng.uniform(-0.1, 0.1, (200, 64, 3))
    plants = {dt: CWPlant(n=N, mass=M, dtype=dt, increment=True) for dt in ("float32", "float64")}
    step = {dt: jax.jit(p.step) for dt, p in plants.items()}
    s = {dt: p.init(jnp.asarray(x)) for dt, p in plants.items()}
    ref = x.copy()
    for u in us:
        ref = ref @ Phi.T + u @ Gam.T
        s = {dt: step[dt](s[dt], jnp.asarray(u)) for dt in s}
    np.testing.assert_allclose(np.asarray(s["float64"].rel), ref, rtol=0, atol=1e-9)
    err = np.abs(np.asarray(s["float32"].rel, np.float64) - ref)
    assert err[:, :3].max() < 3e-4 and err[:, 3:].max() < 1e-6


def test_gym_waypoint_id_passes_env_checker():
    """The waypoint task through the same adapter: spec, rgb_array render, reset options."""
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from jaxsat.gym import register_envs

    assert "jaxsat/Waypoint-v0" in register_envs()
    env = gymnasium.make("jaxsat/Waypoint-v0", render_mode="rgb_array", max_time=5.0)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0, options={"start": [5.0, 0.0, 0.0], "goal": [0.0, 0.0, 0.0]})
    np.testing.assert_allclose(obs, [0.005, 0, 0, 0, 0, 0], rtol=1e-6)
    _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
    assert term and not trunc and info["success"]
    assert env.render().shape == (160, 320, 3)


def test_a_braking_feedback_law_docks_every_fresh_episode():
    """The task is solvable as defined: flying at 0.6 v_lim toward the chief (capped at d / 2
    per s, the CW drift cancelled) docks every one of 256 fresh default episodes in time."""
    from jaxsat.dynamics.cw import cw_drift

    env = DockingEnv()
    p = env.params

    def law(obs):
        r, v = obs[:3], obs[3:6]
        d = jnp.linalg.norm(r)
        speed = jnp.minimum(0.6 * (0.2 + 2 * p.n * (d - 0.5)), 0.5 * d)
        a = (-r / jnp.maximum(d, 1e-6) * speed - v) / p.dt - cw_drift(obs[:6], p.n)
        return p.mass * a / p.f_c

    def episode(key):
        def body(c, _):
            s, status, steps = c
            s2 = env.step(s, law(s.obs))
            live = status == 0
            s = jax.tree.map(lambda a, b: jnp.where(live, b, a), s, s2)
            return (s, jnp.where(live, s2.info["status"], status), steps + live), None

        init = (env.reset(key), jnp.int32(0), jnp.int32(0))
        return jax.lax.scan(body, init, None, length=p.max_steps)[0][1:]

    status, steps = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(123), 256))
    assert [STATUS_NAMES[int(c)] for c in set(np.asarray(status).tolist())] == ["Success"]
    assert int(steps.max()) < p.max_steps


def test_training_wrappers_reset_to_fresh_episodes():
    """wrap_for_training (PPO's wrappers) on the docking env: an ended episode restarts from a
    fresh start of the task's distribution, and the time limit is brax's truncation."""
    from jaxsat.envs import wrap_for_training

    env = wrap_for_training(DockingEnv(DockingParams(max_time=3.0)), episode_length=50)
    s = env.reset(jax.random.split(jax.random.PRNGKey(0), 4))
    step = jax.jit(env.step)
    first = np.asarray(s.obs)
    for _ in range(3):
        s = step(s, jnp.zeros((4, 3)))
    assert s.done.tolist() == [1.0] * 4 and s.info["truncation"].tolist() == [1.0] * 4
    fresh = np.asarray(s.obs)  # the new episodes' first observations
    assert not np.allclose(fresh, first)
    r = np.linalg.norm(fresh[:, :3], axis=1)
    assert (r >= 100.0).all() and (r <= 150.0).all()
    assert s.info["episode_count"].tolist() == [1] * 4


@pytest.mark.parametrize("pattern", ["none", "one", "budget", "over", "all"])
def test_replace_done_makes_only_the_done_rows(pattern):
    """replace_done with a budget: the rows of the done envs replaced by fresh ones made for
    those rows, every other row untouched, as the unbudgeted select (a numpy reference)."""
    from jaxsat.envs.wrappers import replace_done

    B, budget = 8, 3
    done = {
        "none": [0] * 8,
        "one": [0, 0, 0, 0, 0, 1, 0, 0],
        "budget": [1, 0, 0, 1, 0, 0, 0, 1],
        "over": [1, 1, 0, 1, 0, 1, 0, 0],
        "all": [1] * 8,
    }[pattern]
    done = np.asarray(done, np.float32)
    cur = (np.arange(B * 2, dtype=np.float32).reshape(B, 2), -np.arange(B, dtype=np.int32))
    made = []

    def fresh(rows):
        made.append(rows.shape[0])
        return (100.0 + jnp.stack([rows, rows], -1).astype(jnp.float32), 1000 + rows)

    got = jax.jit(lambda d: replace_done(d, fresh, cur, budget))(jnp.asarray(done))
    want0 = np.where(done[:, None] > 0, 100.0 + np.arange(B)[:, None], cur[0])
    want1 = np.where(done > 0, 1000 + np.arange(B), cur[1])
    np.testing.assert_array_equal(np.asarray(got[0]), want0)
    np.testing.assert_array_equal(np.asarray(got[1]), want1)
    assert sorted(made) == [budget, B]  # the two branches: budget rows, or all B when over


def test_budgeted_auto_reset_equals_the_full_one():
    """FreshAutoResetWrapper with an env's reset_budget_fraction gives the states of the
    unbudgeted wrapper, over steps with no env done and a step where all are (over budget)."""
    from jaxsat.envs import wrap_for_training

    def run(frac):
        base = DockingEnv(DockingParams(max_time=3.0))
        if frac is not None:
            base.reset_budget_fraction = frac
        env = wrap_for_training(base, episode_length=50)
        s = env.reset(jax.random.split(jax.random.PRNGKey(0), 4))
        step = jax.jit(env.step)
        out = []
        for t in range(7):
            s = step(s, jnp.full((4, 3), 0.1 * (t % 3) - 0.1))
            out.append((np.asarray(s.obs), np.asarray(s.done)))
        return out

    for (o1, d1), (o2, d2) in zip(run(None), run(0.25), strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
